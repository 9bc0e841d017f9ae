"""`vgpi generate`'s writers, read back by other libraries' readers: json, pyarrow, datasets."""

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from vgpi.formats import instructions_io
from vgpi.formats.instructions_io import write_instructions
from vgpi.model import InstructionTable

TRICKY = [
    'pick the "red" cup',
    "back\\slash",
    "new\nline\tand\x01control",
    "café ☕ 😀",
    "",
    "plain",
    "plain",  # a repeat
]


def tricky_table() -> InstructionTable:
    n = len(TRICKY)
    box = np.array([[10.125, 20.5, 30.0, 40.0]] * n, np.float32) + np.arange(n)[:, None]
    ref = np.full((n, 4), np.nan, np.float32)
    ref[1] = [1.0, 2.0, 3.0, 4.5]
    return InstructionTable.from_columns(
        uid=np.arange(n, dtype=np.int64),
        image_id=[f"ENV1/{i % 2:04d}" for i in range(n)],
        action=["pick"] * (n - 2) + ["place"] * 2,
        text=TRICKY,
        box=box,
        reference_box=ref,
        preposition=["", "on 'top'", "", "", "", "", ""],
        generator="gvcci",
        generator_version="v\\1",
        template=["I/name"] * n,
    )


def expected_rows(table: InstructionTable, prefix: str) -> list[dict]:
    rows = []
    for i in range(len(table)):
        ref = table.reference_box[i]
        rows.append(
            {
                "uid": f"{prefix}{table.uid[i]}",
                "image_id": table.image_id[i],
                "action": table.action[i],
                "instruction": table.text[i],
                "box": [round(float(v), 3) for v in table.box[i]],
                "reference_box": None if np.isnan(ref).any() else [round(float(v), 3) for v in ref],
                "preposition": table.preposition[i],
                "generator": table.generator[i],
                "generator_version": table.generator_version[i],
                "template": table.template[i],
            }
        )
    return rows


@pytest.mark.parametrize("chunk,text_uids", [(3, False), (50_000, False), (3, True)])
def test_jsonl_is_what_json_reads(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, chunk: int, text_uids: bool
) -> None:
    monkeypatch.setattr(instructions_io, "CHUNK", chunk)
    table = tricky_table()
    if text_uids:  # uids from a file, not row numbers from a generator
        table = table.with_uid_prefix('ENV1/"q"-')
    (path,) = write_instructions(table, tmp_path / "t.jsonl", uid_prefix="gvcci/")
    text = path.read_text(encoding="utf-8")
    assert "café ☕ 😀" in text and "\\u0001" in text  # UTF-8 kept; control chars escaped
    lines = text.split("\n")
    assert lines[-1] == "" and len(lines) == len(table) + 1
    assert [json.loads(line) for line in lines[:-1]] == expected_rows(table, "gvcci/")


@pytest.mark.parametrize("chunk", [3, 50_000])
def test_parquet_reads_back_in_row_groups(tmp_path: Path, monkeypatch, chunk: int) -> None:
    import datasets

    monkeypatch.setattr(instructions_io, "CHUNK", chunk)
    table = tricky_table()
    (path,) = write_instructions(table, tmp_path / "t.parquet", uid_prefix="gvcci/")
    assert pq.ParquetFile(path).metadata.num_row_groups == math.ceil(len(table) / chunk)
    ds = datasets.load_dataset("parquet", data_files=str(path), split="train")
    expected = expected_rows(table, "gvcci/")
    assert ds["instruction"] == TRICKY
    assert ds["uid"] == [r["uid"] for r in expected]
    np.testing.assert_array_equal(np.array(ds["box"], np.float32), table.box)
    refs = np.array(ds["reference_box"], np.float32)
    np.testing.assert_array_equal(refs, table.reference_box)  # NaN where there is none


@pytest.mark.parametrize("suffix", ["jsonl", "parquet"])
def test_an_empty_table(tmp_path: Path, suffix: str) -> None:
    (path,) = write_instructions(InstructionTable.empty(), tmp_path / f"e.{suffix}")
    if suffix == "jsonl":
        assert path.read_bytes() == b""
    else:
        assert pq.read_table(path).num_rows == 0


def test_generate_imports_neither_pandas_torch_nor_datasets(real_dir: Path, tmp_path: Path) -> None:
    """Each would add 0.2-3 s to every `vgpi generate` (the benchmark's whole-process figure)."""
    det = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    code = (
        "import sys\n"
        "from vgpi.cli import main\n"
        "for suffix in ('parquet', 'jsonl', 'pth'):\n"
        f"    main(['generate', '--detections', {str(det)!r}, '--image-size', '372x216',\n"
        f"          '--out', {str(tmp_path)!r} + '/g.' + suffix])\n"
        "print(sorted(m for m in ('pandas', 'torch', 'datasets') if m in sys.modules))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip().splitlines()[-1] == "[]"


def test_thread_imap_keeps_the_order_and_reads_ahead_only_a_little() -> None:
    from vgpi.engine import thread_imap

    pulled = []

    def items():
        for k in range(20):
            pulled.append(k)
            yield k

    out = thread_imap(lambda k: k * k, items(), workers=2)
    assert next(out) == 0 and len(pulled) == 4  # 2 x workers submitted, then one at a time
    assert list(out) == [k * k for k in range(1, 20)]

    def fails(k: int) -> int:
        if k == 3:
            raise ValueError("job 3")
        return k

    with pytest.raises(ValueError, match="job 3"):
        list(thread_imap(fails, range(10)))
