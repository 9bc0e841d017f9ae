"""Hostile and broken inputs, full disks and killed builds: every attack of the reliability audit
(docs/reliability.md) has a test here. Attack files are made in the test and kept small."""

from __future__ import annotations

import errno
import os
import pickle
import shutil
import signal
import struct
import subprocess
import sys
import zipfile
import zlib
from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.errors import FormatError, VgpiError
from vgpi.formats import hf
from vgpi.formats.pth import load_pth

# --- helpers -----------------------------------------------------------------------------------


def _lines(err: str) -> list[str]:
    return [
        line
        for line in err.replace("\r", "\n").splitlines()
        if line.strip() and "it/s]" not in line and "shard/s]" not in line and "/s]" not in line
    ]


def _no_traceback(capsys: pytest.CaptureFixture[str]) -> list[str]:
    out = capsys.readouterr()
    assert "Traceback" not in out.err and "Traceback" not in out.out
    return _lines(out.err)


@pytest.fixture()
def src(release: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "src"
    shutil.copytree(release, dst)
    return dst


def _build(src: Path, out: Path, *extra: str) -> int:
    return main(["build", "--source", str(src), "--out", str(out), *extra])


def _set_test_e(src: Path, records: list) -> None:
    import torch

    torch.save(records, src / "Test-E.pth", _use_new_zipfile_serialization=False)


def tiny_png_header(width: int, height: int) -> bytes:
    """A PNG whose header claims `width` x `height` (a decompression bomb's first bytes)."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (
            struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
        )

    ihdr = struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0)
    return (
        b"\x89PNG\r\n\x1a\n"
        + chunk(b"IHDR", ihdr)
        + chunk(b"IDAT", zlib.compress(b"\x00" * 64))
        + chunk(b"IEND", b"")
    )


# --- 1. the official layout --------------------------------------------------------------------


def test_the_official_readme_layout_builds(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    data = tmp_path / "data"
    (data / "train").mkdir(parents=True)
    (data / "test").mkdir()
    for name in ("ENV1_train", "ENV2_train"):
        shutil.move(src / name, data / "train" / name)
    for name in (
        "Test-H.tsv",
        "Test-R.tsv",
        "Test-E.pth",
        "Test-E",
        "ENV1_generated_samples.pth",
        "ENV2_generated_samples.pth",
    ):
        shutil.move(src / name, data / "test" / name)
    shutil.move(src / "detection_results", data / "detection_results")
    assert _build(data, tmp_path / "out") == 0
    err = capsys.readouterr().err
    assert "found" in err and "test/Test-H.tsv" in err and "train/ENV1_train" in err
    assert set(hf.read_manifest(tmp_path / "out")["configs"]) >= {
        "test-h",
        "test-r",
        "test-e",
        "train-env1",
    }


# --- 2. inert pickles that would exhaust the reader --------------------------------------------


def _proto2(body: bytes) -> bytes:
    return b"\x80\x02" + body + b"."


def hash_bomb(levels: int = 60) -> bytes:
    """{t60: None} where t_i = (t_{i-1}, t_{i-1}) through the memo: 2^60 tuples to hash."""
    body = b"}" + b")q\x00"
    for i in range(1, levels + 1):
        body += b"h" + bytes([i - 1]) + b"h" + bytes([i - 1]) + b"\x86q" + bytes([i]) + b"0"
    return _proto2(body + b"h" + bytes([levels]) + b"Ns")


def list_bomb(levels: int = 60) -> bytes:
    """The same doubling with lists: any walk over it (a repr, a conversion) never ends."""
    body = b"]q\x00"
    for i in range(1, levels + 1):
        body += (
            b"]q"
            + bytes([i])
            + b"(h"
            + bytes([i - 1])
            + b"h"
            + bytes([i - 1])
            + b"e0"
            + b"h"
            + bytes([i])
        )
        body = body  # each level refers to the previous list twice
    return _proto2(body)


def reduce_dag(levels: int = 5, width: int = 100) -> bytes:
    """r_k = encode((r_{k-1},) * 100) through the memo: results of calls may repeat (numpy's
    dtype does), but this tree has 100^5 nodes in 3 KB; counted at each memo get, not at the end."""
    body = b"c_codecs\nencode\nq\x00h\x00X\x01\x00\x00\x00a\x85Rq\x01"
    for k in range(1, levels + 1):
        body += b"h\x00(" + (b"h" + bytes([k])) * width + b"t\x85Rq" + bytes([k + 1])
    return _proto2(body)


ATTACKS = {
    "call-result DAG": (reduce_dag(), "over 20,000,000 objects"),
    "hash bomb": (hash_bomb(), "a container is referenced twice"),
    "list bomb": (list_bomb(), "a container is referenced twice"),
    "1M-deep tuple": (_proto2(b")" + b"\x85" * 1_000_000), "nested deeper than 64 levels"),
    "memo index bomb": (_proto2(b"Nr\xff\xff\xff\x7f"), "memo index 2147483647 out of line"),
    "dangling memo get": (_proto2(b"h\x05"), "memo index was never stored"),
    "no stop": (b"\x80\x02N", "not a readable pickle"),
}


@pytest.mark.parametrize("case", sorted(ATTACKS))
def test_inert_pickle_bombs_fail_fast_with_one_line(case: str, tmp_path: Path) -> None:
    data, expected = ATTACKS[case]
    p = tmp_path / "bomb.pth"
    p.write_bytes(data)
    with pytest.raises(FormatError, match=expected):
        load_pth(p)


def test_a_zip_that_inflates_past_the_limit_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from vgpi.formats import pth

    monkeypatch.setattr(pth, "MAX_INFLATED", 1 << 20)
    p = tmp_path / "zipbomb.pth"
    with zipfile.ZipFile(p, "w", zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("archive/data.pkl", b"\x80\x02" + b"N0" * (1 << 20) + b"N.")
    assert p.stat().st_size < 50_000
    with pytest.raises(FormatError, match="inflates to 2 MiB; refused"):
        load_pth(p)


def test_too_many_objects_is_refused(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from vgpi.formats import pickle_guard

    monkeypatch.setattr(pickle_guard, "MAX_OBJECTS", 10_000)
    p = tmp_path / "many.pth"
    p.write_bytes(pickle.dumps([[i, "bad"] for i in range(20_000)], protocol=2))
    with pytest.raises(FormatError, match="over 10,000 objects"):
        load_pth(p)


def test_the_guard_accepts_every_real_layout(tmp_path: Path, real_dir: Path) -> None:
    import torch

    obj = {"0000.png": [["cup", [1.0, 2.0, 3.0, 4.0, 0.5], np.arange(400, dtype=np.float32)]]}
    for zip_layout in (True, False):
        p = tmp_path / f"attr-{zip_layout}.pth"
        torch.save(obj, p, _use_new_zipfile_serialization=zip_layout)
        got = load_pth(p)
        assert np.asarray(got["0000.png"][0][2]).tolist() == list(range(400))
    real = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    assert load_pth(real) == torch.load(real, weights_only=True)


# --- 3. odd values: one line, never a traceback ------------------------------------------------


def _detections_file(tmp_path: Path, value: object) -> Path:
    p = tmp_path / "ENV1_train_x_detection_results.pth"
    p.write_bytes(pickle.dumps({"0000.png": value}, protocol=2))
    return p


@pytest.mark.parametrize(
    "value, expected",
    [
        ([["cup", [10**400, 0, 1, 1, 0.5]]], "bad detection list"),
        ([{"class": "cup"}], "a detection is not a list"),
        ({"not": "a list"}, "expected a list of detections"),
        ([[["x"] * 3, [0, 0, 1, 1, 0.5]]], "a class name is not a string"),
        ([["cup \ud800", [0, 0, 1, 1, 0.5]]], "a class name is not valid Unicode text"),
    ],
)
def test_odd_detection_values_are_one_problem(tmp_path: Path, value: object, expected: str) -> None:
    from vgpi.formats.official import read_detections

    with pytest.raises(FormatError, match=expected):
        read_detections(_detections_file(tmp_path, value))


def test_a_file_name_with_a_lone_surrogate_is_one_problem(tmp_path: Path) -> None:
    from vgpi.formats.official import read_detections

    p = tmp_path / "d.pth"
    p.write_bytes(pickle.dumps({"00\udc01.png": [["cup", [0, 0, 1, 1, 0.5]]]}, protocol=2))
    with pytest.raises(FormatError, match=r"d\.pth: record '00\\udc01.png': .*not valid Unicode"):
        read_detections(p)


def test_a_deep_list_as_a_box_is_refused(tmp_path: Path) -> None:
    deep: list = [0]
    for _ in range(100):
        deep = [deep]
    p = tmp_path / "deep.pth"
    p.write_bytes(pickle.dumps({"0000.png": [["cup", deep]]}, protocol=2))
    with pytest.raises(FormatError, match="nested deeper than 64"):
        load_pth(p)


def test_non_utf8_tsv_is_one_problem(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    raw = (src / "Test-H.tsv").read_bytes().split(b"\n")
    raw[1] = raw[1].replace(b"pick", b"pi\xffck", 1)
    (src / "Test-H.tsv").write_bytes(b"\n".join(raw))
    assert _build(src, tmp_path / "out") == 2
    err = [x for x in _no_traceback(capsys) if not x.startswith("vgpi build: found")]
    assert len(err) == 1 and "Test-H.tsv: record line 2: not UTF-8 text" in err[0]


@pytest.mark.parametrize(
    "name, expected",
    [
        ("../../../outside.png", "leaves Test-E/"),
        ("/etc/hostname", "leaves Test-E/"),
        ("00\x0001.png", "leaves Test-E/"),
    ],
)
def test_test_e_file_names_that_leave_the_folder_are_refused(
    src: Path, tmp_path: Path, name: str, expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    outside = tmp_path / "outside.png"
    shutil.copy(next((src / "Test-E").glob("*.png")), outside)
    _set_test_e(src, [[name, "", [1.0, 1.0, 20.0, 20.0], "pick the cup", ""]])
    assert _build(src, tmp_path / "out") == 2
    err = [x for x in _no_traceback(capsys) if not x.startswith("vgpi build: found")]
    assert any(expected in line and "Test-E.pth: record 0" in line for line in err)
    assert not (tmp_path / "out").exists()


def test_a_decompression_bomb_png_is_refused(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    first = next((src / "ENV1_train").glob("*.png"))
    first.write_bytes(tiny_png_header(30000, 30000))
    assert _build(src, tmp_path / "out") == 2
    err = _no_traceback(capsys)
    assert any(f"{first}: image is too large" in line for line in err)


# --- 4. links, special files ------------------------------------------------------------------


def test_links_that_leave_the_source_are_refused(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    outside = tmp_path / "secret.png"
    first = next((src / "ENV1_train").glob("*.png"))
    shutil.copy(first, outside)
    first.unlink()
    first.symlink_to(outside)
    assert _build(src, tmp_path / "out") == 2
    assert any("a link that leaves the folder; refused" in x for x in _no_traceback(capsys))


def test_a_dangling_test_e_pth_is_reported(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    (src / "Test-E.pth").unlink()
    (src / "Test-E.pth").symlink_to(tmp_path / "nowhere.pth")
    assert _build(src, tmp_path / "out") == 2
    assert any("Test-E.pth: a link that points nowhere" in x for x in _no_traceback(capsys))


def test_a_fifo_never_hangs_the_build(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fifo = src / "Test-E" / "9999.png"
    os.mkfifo(fifo)
    _set_test_e(src, [["9999.png", "", [1.0, 1.0, 20.0, 20.0], "pick the cup", ""]])
    signal.alarm(20)  # a hang fails the test instead of the suite
    try:
        assert _build(src, tmp_path / "out") == 2
    finally:
        signal.alarm(0)
    assert any("not a regular file" in x for x in _no_traceback(capsys))


def test_an_empty_test_e_is_refused(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _set_test_e(src, [])
    assert _build(src, tmp_path / "out") == 2
    assert any("Test-E.pth: no usable records" in x for x in _no_traceback(capsys))


# --- 5. image formats -------------------------------------------------------------------------


def test_postscript_never_reaches_ghostscript(
    src: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    marker = tmp_path / "gs-ran"
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir()
    (bin_dir / "gs").write_text(f"#!/bin/sh\ntouch {marker}\n")
    (bin_dir / "gs").chmod(0o755)
    monkeypatch.setenv("PATH", f"{bin_dir}{os.pathsep}{os.environ['PATH']}")
    eps = b"%!PS-Adobe-3.0 EPSF-3.0\n%%BoundingBox: 0 0 10 10\nshowpage\n"
    next((src / "ENV1_train").glob("*.png")).write_bytes(eps)
    assert _build(src, tmp_path / "out") == 2
    assert any("not a decodable PNG or JPEG" in x for x in _no_traceback(capsys))
    assert not marker.exists()


# --- 6. the output folder ---------------------------------------------------------------------


def test_out_with_foreign_files_is_refused_and_kept(
    built: Path, src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "site"
    shutil.copytree(built, out)
    (out / "index.html").write_text("<html>mine</html>")
    assert _build(src, out) == 2
    assert (out / "index.html").read_text() == "<html>mine</html>"
    assert any("holds index.html, which vgpi did not write" in x for x in _no_traceback(capsys))


@pytest.mark.parametrize("kind", ["file", "link"])
def test_out_that_is_a_file_or_a_link_is_one_line(
    src: Path, tmp_path: Path, kind: str, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "out"
    if kind == "file":
        out.write_text("x")
    else:
        (tmp_path / "real").mkdir()
        out.symlink_to(tmp_path / "real")
    assert _build(src, out) == 2
    err = [x for x in _no_traceback(capsys) if not x.startswith("vgpi build: found")]
    assert len(err) == 1 and ("not a folder" in err[0] or "symbolic link" in err[0])
    assert out.is_symlink() == (kind == "link")


def test_a_rebuild_replaces_a_vgpi_folder_and_removes_dead_temporaries(
    src: Path, tmp_path: Path
) -> None:
    out = tmp_path / "vgpi"
    assert _build(src, out) == 0
    stale = tmp_path / ".vgpi.tmp-999999"
    (stale / "scenes").mkdir(parents=True)
    live = tmp_path / f".vgpi.old-{os.getppid()}"  # a live process's folder stays
    live.mkdir()
    assert _build(src, out) == 0
    assert not stale.exists() and live.exists()


# --- 7. eval checks what it scores; validate covers the card ----------------------------------


def test_eval_refuses_a_changed_shard(
    built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import pyarrow.parquet as pq

    folder = tmp_path / "b"
    shutil.copytree(built, folder)
    shard = folder / hf.shard_path("test-h", "test")
    t = pq.read_table(shard)
    pq.write_table(t.slice(0, len(t) - 1), shard)
    assert (
        main(
            [
                "eval",
                "--model",
                "largest-box",
                "--data",
                str(folder),
                "--split",
                "test-h",
                "--out",
                str(tmp_path / "r"),
            ]
        )
        == 2
    )
    assert any("sha256 differs from the manifest" in x for x in _no_traceback(capsys))


def test_validate_covers_the_card_and_malformed_manifests(
    built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "b"
    shutil.copytree(built, folder)
    (folder / "README.md").write_text((folder / "README.md").read_text() + "\nedited\n")
    assert main(["validate", str(folder)]) == 1
    assert any("card changed" in x for x in _no_traceback(capsys))
    (folder / "manifest.json").write_text("{not json")
    assert main(["validate", str(folder)]) == 1
    assert main(["info", str(folder)]) == 2
    err = _no_traceback(capsys)
    assert any("unreadable manifest" in x for x in err)


# --- 8. environment errors --------------------------------------------------------------------


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EROFS, errno.EBUSY])
def test_disk_errors_are_one_line_and_leave_no_temporary(
    sim_built: Path,
    tmp_path: Path,
    code: int,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import pyarrow.parquet as pq

    def fail(*args: object, **kwargs: object) -> None:
        raise OSError(code, os.strerror(code), str(tmp_path / "out.parquet"))

    monkeypatch.setattr(pq.ParquetWriter, "write_table", fail)  # a row group's write
    out = tmp_path / "out.parquet"
    assert main(["generate", "--data", str(sim_built), "--out", str(out)]) == 1
    err = _no_traceback(capsys)
    assert err[-1].startswith("vgpi generate: error:") and os.strerror(code) in err[-1]
    assert list(tmp_path.iterdir()) == []


def test_sigterm_stops_a_build_quietly_and_cleanly(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    proc = subprocess.Popen(
        [sys.executable, "-m", "vgpi.cli", "build", "--scale", "0.05", "--out", str(out)],
        stderr=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    import time

    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=60)
    assert "Traceback" not in err
    leftovers = [p.name for p in tmp_path.iterdir()]
    assert leftovers in ([], ["sim"]), leftovers  # absent, or finished before the signal


# --- 9. eval inputs ---------------------------------------------------------------------------


@pytest.mark.parametrize(
    "content, expected",
    [
        (b'{"uid": "\xff"}\n', "not UTF-8 text"),
        (b"[" * 100_000 + b"]" * 100_000, "nested too deeply"),
        (b'{"uid": "x", "box": [' + b"1," * 600_000 + b"1]}\n", "longer than"),
    ],
)
def test_bad_predictions_files_are_one_line(
    sim_built: Path,
    tmp_path: Path,
    content: bytes,
    expected: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    p = tmp_path / "p.jsonl"
    p.write_bytes(content)
    assert (
        main(
            [
                "eval",
                "--predictions",
                str(p),
                "--data",
                str(sim_built),
                "--split",
                "test-r",
                "--out",
                str(tmp_path / "o"),
            ]
        )
        == 2
    )
    err = _no_traceback(capsys)
    assert len(err) == 1 and expected in err[0]


@pytest.mark.parametrize("which", ["missing", "folder"])
def test_a_missing_or_folder_predictions_file_is_one_line(
    sim_built: Path, tmp_path: Path, which: str, capsys: pytest.CaptureFixture[str]
) -> None:
    p = tmp_path / "p.jsonl"
    if which == "folder":
        p.mkdir()
    code = main(["eval", "--predictions", str(p), "--data", str(sim_built), "--split", "test-r"])
    assert code != 0 and len(_no_traceback(capsys)) <= 1


class Sleeper:
    name = "sleeper"

    def predict(self, scene, texts):
        import time

        time.sleep(30)


class Scalar:
    name = "scalar"

    def predict(self, scene, texts):
        return 3.0


class WrongSignature:
    name = "wrong"

    def predict(self, scene):
        return None


@pytest.mark.parametrize(
    "model, extra, expected",
    [
        ("test_reliability:Sleeper", ["--timeout", "0.5"], "no answer within 0.5 s"),
        ("test_reliability:Scalar", [], "the answer has shape []"),
        ("test_reliability:WrongSignature", [], "TypeError"),
    ],
)
def test_misbehaving_models_are_one_line(
    sim_built: Path,
    tmp_path: Path,
    model: str,
    extra: list[str],
    expected: str,
    capsys: pytest.CaptureFixture[str],
) -> None:
    sys.path.insert(0, str(Path(__file__).parent))
    assert (
        main(
            [
                "eval",
                "--model",
                model,
                "--data",
                str(sim_built),
                "--split",
                "test-r",
                "--out",
                str(tmp_path),
                *extra,
            ]
        )
        == 2
    )
    err = _no_traceback(capsys)
    assert len(err) == 1 and expected in err[0]


# --- 10. bounded error output -----------------------------------------------------------------


def test_many_bad_records_print_fifty_lines_and_a_count(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    _set_test_e(src, [["0001.png", "", [1.0, 1.0, 2.0], "bad box", ""] for _ in range(5000)])
    listing = tmp_path / "problems.txt"
    assert _build(src, tmp_path / "out", "--problems-file", str(listing)) == 2
    err = [x for x in _no_traceback(capsys) if not x.startswith("vgpi build: found")]
    assert len(err) <= 52 and "... and " in err[-1] and "more" in err[-1]
    assert len(listing.read_text().splitlines()) >= 5000


# --- 11. messages -----------------------------------------------------------------------------


def test_torch_refusals_never_advise_weights_only_false(tmp_path: Path) -> None:
    import torch

    p = tmp_path / "t.pth"
    torch.save({"t": torch.zeros(2), "x": np.random.default_rng(0)}, p)
    with pytest.raises(VgpiError) as exc:
        load_pth(p)
    assert "weights_only=False" not in str(exc.value) and "\n" not in str(exc.value)


# --- 12. the command line ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "argv, expected",
    [
        (["info", "/nonexistent/folder"], "no such folder"),
        (["eval", "--model", "lexical", "--data", "/nonexistent/folder"], "no such folder"),
        (
            [
                "export",
                "/nonexistent/folder",
                "--config",
                "test-h",
                "--format",
                "ofa",
                "--out",
                "x.tsv",
            ],
            "no such folder",
        ),
    ],
)
def test_missing_folders_are_one_line(
    argv: list[str], expected: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    err = _no_traceback(capsys)
    assert len(err) == 1 and expected in err[0]


def test_an_unknown_config_is_one_line(
    built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(
            [
                "export",
                str(built),
                "--config",
                "test-x",
                "--format",
                "ofa",
                "--out",
                str(tmp_path / "x.tsv"),
            ]
        )
        == 2
    )
    err = _no_traceback(capsys)
    assert len(err) == 1 and "no instruction config 'test-x'" in err[0]


@pytest.mark.parametrize(
    "argv",
    [
        ["--scale", "nan"],
        ["--scale", "0"],
        ["--scale", "-1"],
        ["--scale", "inf"],
        ["--version", "abc"],
    ],
)
def test_bad_build_options_are_refused(
    argv: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["build", "--out", str(tmp_path / "x"), *argv])
    assert exc.value.code == 2 and not (tmp_path / "x").exists()
    assert "Traceback" not in capsys.readouterr().err


# --- fuzz: the readers never trace back --------------------------------------------------------


def _mutations(data: bytes, seed: int, n: int = 6) -> bytes:
    rng = np.random.default_rng(seed)
    buf = bytearray(data)
    for _ in range(n):
        op = rng.integers(0, 3)
        i = int(rng.integers(0, max(1, len(buf))))
        if op == 0 and buf:
            buf[i] = int(rng.integers(0, 256))
        elif op == 1:
            buf[i:i] = bytes(rng.integers(0, 256, int(rng.integers(1, 8))).astype(np.uint8))
        elif buf:
            del buf[i : i + int(rng.integers(1, 16))]
    return bytes(buf)


ALLOWED = (VgpiError,)


def _fuzz(reader, original: bytes, path: Path, cases: int) -> int:
    refused = 0
    for seed in range(cases):
        path.write_bytes(_mutations(original, seed))
        try:
            reader(path)
        except ALLOWED:
            refused += 1
    return refused


def test_fuzz_the_readers_zero_tracebacks(release: Path, tmp_path: Path) -> None:
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    from vgpi.formats.official import read_detections, read_refexp_tsv, read_sample_list

    tsv = (release / "Test-H.tsv").read_bytes()
    pth = (release / "Test-E.pth").read_bytes()
    det_file = next((release / "detection_results").rglob("*.pth"))
    det = det_file.read_bytes()
    (tmp_path / "Test-E").symlink_to(release / "Test-E")
    target = tmp_path / "f"

    @settings(
        max_examples=150, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True
    )
    @given(seed=st.integers(0, 2**32 - 1), which=st.sampled_from(["tsv", "pth", "det"]))
    def one(seed: int, which: str) -> None:
        data = {"tsv": tsv, "pth": pth, "det": det}[which]
        target.write_bytes(_mutations(data, seed, n=int(seed % 7) + 1))
        try:
            if which == "tsv":
                read_refexp_tsv(target, "test-h")
            elif which == "pth":
                read_sample_list(target, tmp_path / "Test-E", "test-e", "env2")
            else:
                read_detections(target)
        except ALLOWED:
            pass

    one()


def test_a_truncated_train_image_is_reported_under_its_source_path(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The header reads (so the source reader takes it); the full decode in the validation of the
    temporary folder fails: the line must name the user's file, not the deleted temporary."""
    first = next((src / "ENV1_train").glob("*.png"))
    data = first.read_bytes()
    first.write_bytes(data[: len(data) // 2])
    assert _build(src, tmp_path / "out") == 2
    err = [x for x in _no_traceback(capsys) if not x.startswith("vgpi build: found")]
    assert any(str(first) in line for line in err), err
    assert not any(".tmp-" in line for line in err)


def test_overwrite_writes_beside_the_users_files_and_never_replaces_them(
    src: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "site"
    out.mkdir()
    (out / "index.html").write_text("<html>mine</html>")
    assert _build(src, out) == 2
    assert _build(src, out, "--overwrite") == 0
    assert (out / "index.html").read_text() == "<html>mine</html>"
    assert (out / "manifest.json").is_file()
    (out / "README.md").write_text("my own readme")
    (out / "manifest.json").unlink()  # no longer a vgpi build: its README.md is the user's
    assert _build(src, out, "--overwrite") == 2
    assert (out / "README.md").read_text() == "my own readme"
    assert "would replace it; refused" in capsys.readouterr().err
