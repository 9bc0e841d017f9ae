"""`vgpi detect` (module 1) on a tiny random Grounding DINO, the colour classifier on VGPI-Sim's
ground truth, and the post-processing rules on hand-made boxes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.commands.detect import class_agnostic_nms, official_selection


def test_class_agnostic_nms_and_the_official_selection() -> None:
    boxes = np.array([[0, 0, 10, 10], [1, 1, 10, 10], [50, 50, 60, 60], [0, 0, 9, 10]], float)
    scores = np.array([0.9, 0.95, 0.3, 0.2])
    assert class_agnostic_nms(boxes, scores).tolist() == [1, 2]
    s = np.array([0.9] * 3 + [0.1] * 40)
    assert len(official_selection(s)) == 10  # at least 10
    assert len(official_selection(np.full(50, 0.9))) == 36  # at most 36
    assert len(official_selection(np.full(5, 0.1))) == 5


def test_the_colour_classifier_on_ground_truth(sim_built: Path) -> None:
    from vgpi.colour import classify_colours
    from vgpi.formats import hf
    from vgpi.models.get import decode_rgb

    right = total = 0
    for s in hf.read_scenes(sim_built, with_depth=False).values():
        names, scores = classify_colours(decode_rgb(s.read_image_bytes()), s.objects.boxes)
        right += sum(a == b for a, b in zip(names, s.objects.attributes))
        total += len(names)
        assert ((scores > 0) & (scores <= 1)).all()
    assert total > 100 and right / total >= 0.8  # 88.7% on the full test splits (benchmark)


def test_vgpi_detect_writes_files_that_generate_reads(
    tiny_gdino: Path, sim_built: Path, real_dir: Path, tmp_path: Path
) -> None:
    from vgpi.formats.official import read_attribute_vocab, read_detections

    vocab_file = real_dir / "attributes_vocab.txt"
    det, attr = tmp_path / "det.pth", tmp_path / "attr.pth"
    args = [
        "detect",
        "--detector",
        f"hf:{tiny_gdino}",
        "--data",
        str(sim_built),
        "--subset",
        "env1-val",
    ]
    assert (
        main(
            [
                *args,
                "--out",
                str(det),
                "--attributes-out",
                str(attr),
                "--attribute-vocab",
                str(vocab_file),
            ]
        )
        == 0
    )
    dets = read_detections(det)
    attrs = read_detections(attr, read_attribute_vocab(vocab_file))
    assert dets and all(10 <= len(d) <= 36 or len(d) < 10 for d in dets.values())
    assert set(dets) == set(attrs)
    assert all(
        a
        in {
            "red",
            "orange",
            "yellow",
            "green",
            "blue",
            "purple",
            "pink",
            "brown",
            "white",
            "gray",
            "black",
            "",
        }
        for d in attrs.values()
        for a in d.attributes
    )
    out = tmp_path / "gen.parquet"
    gen = [
        "generate",
        "--detections",
        str(det),
        "--attributes",
        str(attr),
        "--attribute-vocab",
        str(vocab_file),
    ]
    assert main([*gen, "--image-size", "372x216", "--out", str(out)]) == 0


def test_detect_refuses_bad_input_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert (
        main(
            [
                "detect",
                "--detector",
                "largest-box",
                "--images",
                str(tmp_path),
                "--out",
                str(tmp_path / "d.pth"),
            ]
        )
        == 2
    )
    assert "hf:<folder" in capsys.readouterr().err
