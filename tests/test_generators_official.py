"""`gvcci-official` against rows computed by hand from the official script's rules, the real ENV1
file, the official attribute files, and the generator options (ambiguity, image size)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.generators.official import OfficialConfig, generate, read_official_class_list
from vgpi.generators.preprocess import SceneInput
from vgpi.model import Detections

W, H = 372, 216


def _scene(
    rows: list[tuple[str, list[float], float]], attrs: Detections | None = None
) -> SceneInput:
    det = Detections(
        np.array([b for _, b, _ in rows], np.float32),
        tuple(c for c, _, _ in rows),
        np.array([s for _, _, s in rows], np.float32),
    )
    return SceneInput("0000.png", W, H, det, attrs)


def test_official_rows_by_hand() -> None:
    """Three cups in a row and a bowl, expressions worked out by hand from the script's rules:
    cups at x-centres 40, 150, 300 (y 100), a bowl at (320, 60), classes {cup, bowl}."""
    cups = [
        ("cup", [30, 90, 50, 110], 0.9),
        ("cup", [140, 90, 160, 110], 0.8),
        ("cup", [290, 90, 310, 110], 0.7),
    ]
    bowl = [("bowl", [310, 50, 330, 70], 0.6)]
    table = generate([_scene(cups + bowl)], OfficialConfig(classes=frozenset({"cup", "bowl"})))
    bare = [t for t in table.text if not t.startswith(("pick the ", "grasp the ", "fetch the "))]
    expected = [
        # cup@40: leftmost, left x3 (three cups), and "next to"/"on the left side of" cup@150
        "leftmost cup",
        "left cup",
        "left cup",
        "left cup",
        "cup next to cup",
        "cup on the left side of cup",
        # cup@150: middle, center, and relations to cup@40
        "middle cup",
        "center cup",
        "cup next to cup",
        "cup on the right side of cup",
        # cup@300 (the LAST cup: the only one with a table location): right side, top? y=100 >
        # 216 * 2 / 5 = 86.4 -> no top; rightmost, right x3; bowl at dx = -20, dy = 40: vertical
        # needs |dx| < 45, |dy| < 120, |dy| > |dx| -> "in front of bowl"
        "cup on the right side of the table",
        "rightmost cup",
        "right cup",
        "right cup",
        "right cup",
        "cup in front of bowl",
        # the bowl (last of its class): right side and top right (y 60 < 86.4); behind of cup@300
        "bowl on the right side of the table",
        "bowl on the top right of the table",
        "bowl behind of cup",
    ]
    assert sorted(bare) == sorted(expected)
    assert len(table) == 4 * len(expected)  # + pick / grasp / fetch copies, duplicates kept
    assert table.text.tolist()[len(expected)] == "pick the " + bare[0]


def test_official_attribute_rule_last_match_wins() -> None:
    cup = [("cup", [100, 100, 140, 140], 0.9)]
    attrs = Detections(
        np.array([[101, 101, 141, 141], [150, 150, 190, 190], [99, 99, 139, 139]], np.float32),
        ("cup", "cup", "red cup"),
        np.array([0.8, 0.7, 0.6], np.float32),
        ("white", "blue", "red"),
        np.array([0.9, 0.95, 0.5], np.float32),
    )
    # the first and third overlap (IoU > 0.4): the lower-scoring third is removed first, so the
    # white one (the only remaining match with IoU > 0.5) names the cup
    table = generate([_scene(cup, attrs)], OfficialConfig(classes=frozenset({"cup"})))
    assert "white cup" in table.text.tolist()


def test_sample_per_image_is_seeded_like_the_script() -> None:
    import random

    cups = [("cup", [30 + 60 * k, 90, 50 + 60 * k, 110], 0.9 - 0.1 * k) for k in range(4)]
    full = generate([_scene(cups)], OfficialConfig(classes=frozenset({"cup"})))
    sampled = generate(
        [_scene(cups)], OfficialConfig(classes=frozenset({"cup"}), sample_per_image=10)
    )
    rows = [(tuple(b), t) for b, t in zip(full.box.tolist(), full.text)]
    expected = random.Random(777).sample(rows, 10)
    assert [(tuple(b), t) for b, t in zip(sampled.box.tolist(), sampled.text)] == expected


def test_official_on_the_real_env1_file(real_dir: Path) -> None:
    """160,476 rows: the official full set (checked row for row against the unmodified official
    functions in a side-by-side run, see docs/findings.md)."""
    from vgpi.formats.official import read_detections

    dets = read_detections(
        real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    )
    classes = read_official_class_list(real_dir / "non_filtering_classes.txt")
    table = generate(
        [SceneInput(k, W, H, d) for k, d in sorted(dets.items())], OfficialConfig(classes=classes)
    )
    assert len(table) == 160_476
    assert any(t.endswith(" behind of cup") or " behind of " in t for t in table.text[:5000])


def test_gvcci_official_needs_the_class_list(
    real_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    det = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    args = [
        "generate",
        "--method",
        "gvcci-official",
        "--detections",
        str(det),
        "--image-size",
        "372x216",
    ]
    assert main([*args, "--out", str(tmp_path / "o.parquet")]) == 2
    assert "needs --class-list" in capsys.readouterr().err
    assert (
        main(
            [
                *args,
                "--class-list",
                str(real_dir / "non_filtering_classes.txt"),
                "--out",
                str(tmp_path / "o.parquet"),
            ]
        )
        == 0
    )


def test_official_attribute_file_reads_and_reaches_the_generator(
    tmp_path: Path, real_dir: Path
) -> None:
    """An attribute file written as the official extractor writes it: torch.save of
    `[class, [x1, y1, x2, y2, conf], float32 scores over the 400 attributes]`."""
    import torch

    from vgpi.formats.official import read_attribute_vocab, read_detections

    vocab = read_attribute_vocab(real_dir / "attributes_vocab.txt")
    red = vocab.index("red")
    scores = np.zeros(400, np.float32)
    scores[red] = 0.9
    torch.save({"0000.png": [["cup", [10.0, 10.0, 50.0, 50.0, 0.8], scores]]}, tmp_path / "a.pth")
    got = read_detections(tmp_path / "a.pth", vocab)["0000.png"]
    assert got.attributes == ("red",) and got.attribute_scores[0] == pytest.approx(0.9)


def test_image_size_is_checked(
    real_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    det = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    for size, expected in (("216x372", "swapped?"), ("0x0", "must be positive")):
        assert (
            main(
                [
                    "generate",
                    "--detections",
                    str(det),
                    "--image-size",
                    size,
                    "--out",
                    str(tmp_path / "o.parquet"),
                ]
            )
            == 2
        )
        assert expected in capsys.readouterr().err
    assert not (tmp_path / "o.parquet").exists()


def test_drop_ambiguous_leaves_no_text_on_two_objects(sim_built: Path) -> None:
    from dataclasses import replace

    from vgpi.formats import hf
    from vgpi.generators import gvcci, pseudoq

    scenes = [
        SceneInput(s.image_id, s.width, s.height, s.detections, s.attribute_detections)
        for s in hf.read_scenes(sim_built, with_images=False, with_depth=False).values()
        if "train" in s.subset
    ]
    for module, config in ((gvcci, gvcci.GvcciConfig()), (pseudoq, pseudoq.PseudoqConfig())):
        full = module.generate(scenes, config)
        clean = module.generate(scenes, replace(config, drop_ambiguous=True))
        assert 0 < len(clean) < len(full)
        pick = clean.select(clean.action == "pick")
        pairs: dict[tuple[str, str], set] = {}
        for i, t, b in zip(pick.image_id, pick.text, pick.box.tolist()):
            pairs.setdefault((i, t), set()).add(tuple(b))
        assert all(len(v) == 1 for v in pairs.values())


def test_pseudoq_spatial_words_use_all_objects_and_skip_people() -> None:
    from vgpi.generators import pseudoq

    # four cups: the top-3 by score are the three on the right; the leftmost (lowest score) is not
    # a target, but it still makes the middle ones "middle", as in the published generator
    cups = [
        ("cup", [10 + 70 * k, 100, 60 + 70 * k, 150], s) for k, s in enumerate((0.5, 0.9, 0.8, 0.7))
    ]
    man = [("man", [0, 0, 200, 200], 0.99)]
    table = pseudoq.generate([_scene(cups + man)])
    texts = set(table.text.tolist())
    assert not any("man" in t.split() for t in texts)
    boxes = {tuple(b) for b in table.box.tolist()}
    assert (10.0, 100.0, 60.0, 150.0) not in boxes  # the fourth cup is not a target
    assert "cup in the middle" in texts  # computed among all four cups


def _pseudoq_class_dir(tmp_path: Path) -> Path:
    tmp_path.mkdir(parents=True, exist_ok=True)
    """A class folder in Pseudo-Q's layout (one class a line, read minus the last character)."""
    for name, classes in (
        ("people", ["man", "woman"]),
        ("hat", ["hat"]),
        ("shirt", ["shirt"]),
        ("pants", ["jeans"]),
        ("shoes", ["shoe"]),
    ):
        (tmp_path / f"detect_{name}_classes.txt").write_text("".join(c + "\n" for c in classes))
    return tmp_path


def test_pseudoq_official_rows_by_hand(tmp_path: Path) -> None:
    """A man with a shirt and two cups, worked out by hand from the published generator's rules:
    the cups 200 px apart get left / right; the man is a target before the cups (people first);
    the shirt (inside him) gives the clothing templates; no command words."""
    from vgpi.generators import pseudoq_official as po

    people, clothes = po.read_class_dir(_pseudoq_class_dir(tmp_path))
    rows = [
        ("man", [10, 10, 90, 200], 0.9),
        ("shirt", [20, 60, 80, 120], 0.8),
        ("cup", [120, 150, 160, 190], 0.7),
        ("cup", [320, 150, 360, 190], 0.6),
    ]
    table = po.generate([_scene(rows)], po.PseudoqOfficialConfig(people=people, clothes=clothes))
    texts = table.text.tolist()
    assert texts[:3] == ["man", "man shirt", "shirt man"]  # the man first, no spatial words
    assert texts[3:] == [
        "cup", "cup left", "cup on the left", "left cup",
        "cup", "cup right", "cup on the right", "right cup",
    ]  # fmt: skip
    assert not any(t.startswith(("pick", "grasp", "fetch")) for t in texts)


def test_pseudoq_official_needs_the_class_dir(
    real_dir: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    det = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    args = [
        "generate",
        "--method",
        "pseudoq-official",
        "--detections",
        str(det),
        "--image-size",
        "372x216",
    ]
    assert main([*args, "--out", str(tmp_path / "o.parquet")]) == 2
    assert "needs --class-dir" in capsys.readouterr().err
    cls = _pseudoq_class_dir(tmp_path / "cls")
    assert main([*args, "--class-dir", str(cls), "--out", str(tmp_path / "o.parquet")]) == 0


def test_official_rows_by_hand_through_an_official_detection_file(tmp_path: Path) -> None:
    """The same hand-computed scene, written as the official detector writes its file
    (`torch.save` of file_name -> [[class, [x1, y1, x2, y2, conf]], ...]), through the CLI."""
    import pyarrow.parquet as pq
    import torch

    dets = {
        "0000.png": [
            ["cup", [30.0, 90.0, 50.0, 110.0, 0.9]],
            ["cup", [140.0, 90.0, 160.0, 110.0, 0.8]],
            ["cup", [290.0, 90.0, 310.0, 110.0, 0.7]],
            ["bowl", [310.0, 50.0, 330.0, 70.0, 0.6]],
            ["table", [0.0, 0.0, 372.0, 216.0, 0.95]],  # not in the class list, and too large
        ]
    }
    torch.save(dets, tmp_path / "ENV1_train_train_pseudo_split0_detection_results.pth")
    (tmp_path / "classes.txt").write_text("__background__\ncup\nbowl\n")
    out = tmp_path / "o.parquet"
    args = ["generate", "--method", "gvcci-official", "--class-list", str(tmp_path / "classes.txt")]
    det = str(tmp_path / "ENV1_train_train_pseudo_split0_detection_results.pth")
    assert main([*args, "--detections", det, "--image-size", "372x216", "--out", str(out)]) == 0
    texts = pq.read_table(out).column("instruction").to_pylist()
    assert len(texts) == 4 * 19 and texts.count("left cup") == 3 and "bowl behind of cup" in texts
    assert "pick the cup on the right side of the table" in texts
