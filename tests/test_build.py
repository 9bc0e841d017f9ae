"""`vgpi build --source` on a small release in the official formats, and every kind of bad input."""

from __future__ import annotations

import base64
import json
import os
import pickle
import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.formats import hf


def test_built_folder_loads_with_datasets_offline(built: Path, tmp_path: Path) -> None:
    import datasets
    from PIL import Image

    ds = datasets.load_dataset(str(built), "test-h", split="test", cache_dir=str(tmp_path))
    row = ds[0]
    assert isinstance(row["image"], Image.Image) and row["image"].size == (372, 216)
    assert row["instruction"].startswith("pick the")
    assert len(row["box"]) == 4 and all(v != v for v in row["reference_box"])  # NaN: no box
    scenes = datasets.load_dataset(str(built), "scenes", cache_dir=str(tmp_path))
    assert set(scenes) == {"env1", "env2"}
    test_e = datasets.load_dataset(str(built), "test-e", split="test", cache_dir=str(tmp_path))
    assert sorted(set(test_e["action"])) == ["pick", "place"]


def test_validate_and_info_pass(built: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", str(built)]) == 0
    assert main(["info", str(built), "--json"]) == 0
    out = capsys.readouterr().out
    assert '"test-h"' in out and '"rows": 6' in out


def test_manifest_lists_sources_shards_and_rows(built: Path, release: Path) -> None:
    m = hf.read_manifest(built)
    assert m["configs"]["test-h"] == {"test": 6}
    assert m["configs"]["train-env1"] == {"train": 20}
    assert "Test-H.tsv" in m["source"]["files"]
    assert all(len(v["sha256"]) == 64 for v in m["files"].values())


def test_two_builds_are_byte_identical(release: Path, built: Path, tmp_path: Path) -> None:
    from vgpi.build import build_official

    again = build_official(release, tmp_path / "again")
    a, b = hf.read_manifest(built), hf.read_manifest(again)
    assert a["files"] == b["files"] and a["fingerprint"] == b["fingerprint"]
    assert (built / "README.md").read_bytes() == (again / "README.md").read_bytes()


def test_validate_catches_a_changed_shard(
    built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    copy = tmp_path / "copy"
    shutil.copytree(built, copy)
    with open(copy / hf.shard_path("test-h", "test"), "ab") as f:
        f.write(b"x")
    assert main(["validate", str(copy)]) == 1
    assert "sha256 differs" in capsys.readouterr().err


def test_validate_catches_test_image_in_train(
    release: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "src"
    shutil.copytree(release, src)
    shutil.copy(src / "Test-E" / "0000.png", src / "ENV2_train" / "0000.png")
    assert main(["build", "--source", str(src), "--out", str(tmp_path / "out")]) != 0
    assert "also in a train split" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def _tsv_edit(
    line_index: int, edit: Callable[[list[str]], list[str] | str]
) -> Callable[[Path], None]:
    def apply(src: Path) -> None:
        path = src / "Test-H.tsv"
        lines = path.read_text().splitlines()
        result = edit(lines[line_index].split("\t"))
        lines[line_index] = result if isinstance(result, str) else "\t".join(result)
        path.write_text("\n".join(lines) + "\n")

    return apply


def _set(col: int, value: str) -> Callable[[list[str]], list[str]]:
    return lambda cols: [*cols[:col], value, *cols[col + 1 :]]


def _truncate(cols: list[str]) -> str:
    line = "\t".join(cols)
    return line[: len(line) // 2]


def _missing_test_e_image(src: Path) -> None:
    (src / "Test-E" / "0001.png").unlink()


def _not_a_pickle(src: Path) -> None:
    (src / "Test-E.pth").write_bytes(b"PK-but-not-really: plain text")


class _Evil:
    def __reduce__(self):
        return (os.system, (f"touch {os.environ['VGPI_TEST_MARKER']}",))


def _code_pickle(src: Path) -> None:
    (src / "Test-E.pth").write_bytes(pickle.dumps([_Evil()], protocol=2))


def _corrupt_train_image(src: Path) -> None:
    (src / "ENV1_train" / "0001.png").write_bytes(b"\x89PNG\r\n\x1a\n truncated")


BAD_INPUTS = {
    "corrupt train image": (
        _corrupt_train_image,
        "ENV1_train/0001.png: not a decodable PNG or JPEG",
    ),
    "truncated line": (_tsv_edit(1, _truncate), "Test-H.tsv: record line 2"),
    "wrong column count": (
        _tsv_edit(2, lambda c: [*c, "extra"]),
        "Test-H.tsv: record line 3: expected 5 tab-separated columns, got 6",
    ),
    "bad base64": (
        _tsv_edit(0, _set(4, "@@not base64@@")),
        "Test-H.tsv: record line 1: image column is not valid base64",
    ),
    "not an image": (
        _tsv_edit(0, _set(4, base64.b64encode(b"hello world").decode())),
        "Test-H.tsv: record line 1: image: not a decodable PNG or JPEG",
    ),
    "box outside": (
        _tsv_edit(3, _set(3, "300,10,400,20")),
        "Test-H.tsv: record line 4: box [300,10,400,20] lies outside the 372 x 216 image",
    ),
    "inverted box": (
        _tsv_edit(3, _set(3, "50,50,10,60")),
        "Test-H.tsv: record line 4: box [50,50,10,60] is inverted",
    ),
    "nan box": (
        _tsv_edit(3, _set(3, "nan,1,10,10")),
        "Test-H.tsv: record line 4: box [nan,1,10,10] is not finite",
    ),
    "empty instruction": (
        _tsv_edit(2, _set(2, " ")),
        "Test-H.tsv: record line 3: instruction is empty",
    ),
    "duplicate uid": (
        _tsv_edit(1, _set(0, "0")),
        "Test-H.tsv: record line 2: duplicate unique id '0'",
    ),
    "missing Test-E image": (
        _missing_test_e_image,
        "Test-E.pth: record 2: image file",
    ),  # + record 3
    "pth not a pickle": (_not_a_pickle, "Test-E.pth: not a readable pickle"),
    "pth runs code": (_code_pickle, "Test-E.pth: refused: the pickle asks to import"),
}


@pytest.mark.parametrize("case", sorted(BAD_INPUTS))
def test_bad_input_gets_one_clear_line_and_no_output(
    case: str,
    release: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    marker = tmp_path / "code-ran"
    monkeypatch.setenv("VGPI_TEST_MARKER", str(marker))
    src = tmp_path / "src"
    shutil.copytree(release, src)
    mutate, expected = BAD_INPUTS[case]
    mutate(src)
    out = tmp_path / "out" / "vgpi"
    assert main(["build", "--source", str(src), "--out", str(out)]) != 0
    err = [
        line
        for line in capsys.readouterr().err.strip().splitlines()
        if not line.startswith("vgpi build: found")  # which release files were read
    ]
    if case == "missing Test-E image":  # two records use the image: one line each, under a count
        assert err[0].endswith("2 problems found:") and "record 3" in err[2]
        err = err[1:2]
    if (
        case == "corrupt train image"
    ):  # the folder and the sample list both name the file, once each
        assert err[0].endswith("2 problems found:") and all(expected in line for line in err[1:])
        err = err[1:2]
    assert len(err) == 1, err
    assert expected in err[0]
    assert str(src) in err[0]
    assert not out.exists() and not (out.parent.exists() and any(out.parent.iterdir()))
    assert not marker.exists()
    assert main(["validate", str(src)]) == 1


def test_validate_reports_every_problem(
    release: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = tmp_path / "src"
    shutil.copytree(release, src)
    _tsv_edit(0, _set(2, ""))(src)
    _tsv_edit(3, _set(3, "50,50,10,60"))(src)
    _missing_test_e_image(src)
    assert main(["validate", str(src)]) == 1
    err = capsys.readouterr().err
    assert (
        "line 1: instruction is empty" in err
        and "line 4: box" in err
        and "Test-E.pth: record 2" in err
    )


def test_release_attribute_detections_reach_the_scenes_detections(
    release: Path, tmp_path: Path
) -> None:
    """The official attribute file (float32 scores over the vocabulary) next to the detection
    file: the built scenes' detections carry the attributes, as VGPI-Sim's do, so lexical and GET
    see them (they used to stay in `attribute_detections` only)."""
    import torch

    src = tmp_path / "src"
    shutil.copytree(release, src)
    vocab = ["red", "blue", "white"]
    (src / "attributes_vocab.txt").write_text("".join(v + "\n" for v in vocab))
    det_dir = src / "detection_results" / "ENV1_train"
    dets = torch.load(
        det_dir / "ENV1_train_train_pseudo_split0_detection_results.pth", weights_only=True
    )
    scores = np.array([0.9, 0.05, 0.05], np.float32)
    attr = {k: [[c, b, scores] for c, b in v] for k, v in dets.items()}
    torch.save(attr, det_dir / "ENV1_train_train_pseudo_split0_attr_detection_results.pth")
    out = build_official_quiet(src, tmp_path / "out")
    scenes = hf.read_scenes(out, with_images=False, with_depth=False)
    s = next(s for s in scenes.values() if s.subset == "env1-train")
    assert len(s.detections) and set(s.detections.attributes) == {"red"}


def build_official_quiet(src: Path, out: Path) -> Path:
    from vgpi.build import build_official

    return build_official(src, out)


def test_shards_are_written_a_row_group_at_a_time_with_the_same_bytes(tmp_path: Path) -> None:
    """Rows that arrive one at a time give the bytes of the whole table written at once, in row
    groups of 100 where rows hold images (a build's memory is a row group, not a shard)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    rng = np.random.default_rng(0)
    table = pa.table(
        {
            "image": [{"bytes": rng.bytes(64), "path": f"{i}.png"} for i in range(250)],
            "n": np.arange(250),
        }
    )
    hf.write_parquet(table, tmp_path / "whole.parquet")
    writer = hf.ShardWriter(tmp_path / "rows.parquet", table.schema)
    for i in range(250):
        writer.write(table.slice(i, 1))
    assert writer.close() == 250
    assert (tmp_path / "rows.parquet").read_bytes() == (tmp_path / "whole.parquet").read_bytes()
    meta = pq.ParquetFile(tmp_path / "rows.parquet").metadata
    assert [meta.row_group(k).num_rows for k in range(meta.num_row_groups)] == [100, 100, 50]
    assert pq.read_table(tmp_path / "rows.parquet").equals(table)


def test_scene_shards_keep_scenes_without_their_pixels(tmp_path: Path) -> None:
    """What a build keeps of a written scene: no pixels or depth; a test scene's image waits in
    a file (its test config embeds it); environments out of order are refused."""
    import dataclasses

    from vgpi.build import SceneShards
    from vgpi.errors import VgpiError
    from vgpi.sim.dataset import SPLITS, build_split_scenes, scaled

    shards = SceneShards(tmp_path)
    spec = scaled(next(s for s in SPLITS if s.name == "test-e"), 0.1)
    scenes, _ = build_split_scenes(spec, 0, workers=1, sink=shards.add)
    assert all(s.image is None and s.depth is None and s.instance_map is None for s in scenes)
    assert all(s.read_image_bytes()[:4] == b"\x89PNG" for s in scenes)
    with pytest.raises(VgpiError, match="arrived out of order"):
        shards.add(dataclasses.replace(scenes[0], image_id="x/0", environment="env1"))
    assert shards.close() == {"env2": len(scenes)}
    import pyarrow.parquet as pq

    rows = pq.read_table(tmp_path / hf.shard_path(hf.SCENES, "env2"))
    written = hf.scenes_from_arrow(rows)
    assert [s.image_id for s in written] == [s.image_id for s in scenes]
    assert all(s.depth is not None and s.image for s in written)


def test_validate_reports_bad_scene_rows(sim_built: Path, tmp_path: Path) -> None:
    """A scenes shard with an undecodable image, a wrong image_sha256, a NaN detection box and a
    repeated image id: one problem each, on the right row (the images are checked two at a time)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from vgpi.validate import validate_folder

    copy = tmp_path / "copy"
    shutil.copytree(sim_built, copy)
    shard = next((copy / "scenes").glob("env1-*.parquet"))
    rows = pq.read_table(shard).to_pylist()
    rows[1]["image"]["bytes"] = b"not a png"
    rows[2]["image_sha256"] = "0" * 64
    rows[3]["detections"]["boxes"][0][2] = float("nan")
    rows[4]["image_id"] = rows[0]["image_id"]
    pq.write_table(pa.Table.from_pylist(rows, schema=pq.read_schema(shard)), shard)
    manifest = json.loads((copy / hf.MANIFEST).read_text())  # as if the build had written it
    manifest["files"][str(shard.relative_to(copy))]["sha256"] = hf.sha256_file(shard)
    manifest["fingerprint"] = hf.fingerprint(manifest["files"])
    (copy / hf.MANIFEST).write_text(json.dumps(manifest))
    found = [str(p) for p in validate_folder(copy)]
    ids = [r["image_id"] for r in rows]

    def one(row: int, text: str) -> bool:
        return sum(f"row {row} ({ids[row]})" in p and text in p for p in found) == 1

    assert one(1, "image does not decode")
    assert one(2, "image_sha256 does not match the image bytes")
    assert one(3, "a detection box is not finite")
    assert one(4, "duplicate image id")
    assert not any(f"row {k} (" in p and "scenes" in p for k in (0, 5, 6) for p in found)
