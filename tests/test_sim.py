"""VGPI-Sim: rendering, depth, detector, annotator, splits, determinism."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from vgpi.formats import hf
from vgpi.sim import annotator
from vgpi.sim.dataset import SPLITS, make_scene, scaled, things_from_truth


def test_small_build_validates_and_loads(sim_built: Path, tmp_path: Path) -> None:
    import datasets

    from vgpi.validate import validate_folder

    assert validate_folder(sim_built) == []
    test_e = datasets.load_dataset(str(sim_built), "test-e", split="test", cache_dir=str(tmp_path))
    place = test_e.filter(lambda r: r["action"] == "place")
    assert len(place) and all(
        len(r["reference_box"]) == 4 and len(r["place_region"]) == 4 for r in place
    )
    scenes = datasets.load_dataset(str(sim_built), "scenes", cache_dir=str(tmp_path))
    row = scenes["env1"][0]
    assert row["width"] == 372 and row["height"] == 216 and len(row["intrinsics"]) == 9


def test_every_test_instruction_refers_to_exactly_one_object(sim_built: Path) -> None:
    scenes = hf.read_scenes(sim_built, with_images=False, with_depth=False)
    checked = 0
    for config in ("test-h", "test-r", "test-e", "val"):
        table = hf.read_instructions(sim_built, config)
        for i in range(len(table)):
            scene = scenes[table.image_id[i]]
            things = things_from_truth(scene.camera_pose, scene.objects)
            desc = json.loads(table.template[i])
            if table.action[i] == "pick":
                assert annotator.resolve(things, desc) == [table.target_instance[i]], table.text[i]
            else:
                assert annotator.resolve(things, desc["reference"]) == [desc["reference_id"]], (
                    table.text[i]
                )
            checked += 1
    assert checked > 20


def test_depth_deprojects_onto_the_surfaces(sim_built: Path) -> None:
    scenes = hf.read_scenes(sim_built, with_images=False)
    for scene in [s for s in scenes.values() if s.subset in ("test-h", "test-e")]:
        K, pose, depth = scene.intrinsics, scene.camera_pose, scene.depth
        v, u = np.mgrid[0 : scene.height, 0 : scene.width]
        z = depth
        pc = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)
        world = pc @ pose[:3, :3].T + pose[:3, 3]
        # the table top is z = 0 in the world: every table pixel must land on it
        table = np.isfinite(z) & (np.abs(world[..., 2]) < 0.01) & (world[..., 1] < 0.9)
        assert table.sum() > 5000
        assert np.abs(world[..., 2][table]).mean() < 1e-3
        # every object pixel lands inside its object's 3D box
        for k, inst in enumerate(scene.objects.instance_ids):
            pts = world[scene.instance_map == inst]
            lo = scene.objects.centers[k] - scene.objects.extents[k] / 2 - 2e-3
            hi = scene.objects.centers[k] + scene.objects.extents[k] / 2 + 2e-3
            assert ((pts >= lo) & (pts <= hi)).all(1).mean() > 0.99


def test_instance_map_gives_the_boxes(sim_built: Path) -> None:
    from vgpi.sim.render import instance_boxes

    for scene in list(hf.read_scenes(sim_built, with_images=False).values())[:10]:
        boxes, _ = instance_boxes(scene.instance_map, scene.objects.instance_ids)
        np.testing.assert_array_equal(boxes, scene.objects.boxes)


def test_same_seed_same_scene_other_seed_other_scene() -> None:
    spec = scaled(SPLITS[1], 0.02)
    a = make_scene(spec, 0, seed=1, n_instructions=3)
    b = make_scene(spec, 0, seed=1, n_instructions=3)
    c = make_scene(spec, 0, seed=2, n_instructions=3)
    assert a.scene.image == b.scene.image and [r["text"] for r in a.instructions] == [
        r["text"] for r in b.instructions
    ]
    assert a.scene.image != c.scene.image


def test_builds_are_byte_identical_for_a_seed(sim_built: Path, tmp_path: Path) -> None:
    from vgpi.sim import build_sim

    again = build_sim(tmp_path / "again", seed=0, scale=0.05)
    other = build_sim(tmp_path / "other", seed=1, scale=0.05)
    assert hf.read_manifest(again)["files"] == hf.read_manifest(sim_built)["files"]
    assert hf.read_manifest(other)["files"] != hf.read_manifest(sim_built)["files"]


def test_detector_is_calibrated_like_the_real_file(sim_built: Path) -> None:
    from vgpi.detection_stats import detection_stats

    scenes = hf.read_scenes(sim_built, with_images=False, with_depth=False)
    stats = detection_stats([s.detections for s in scenes.values() if s.subset == "env1-train"])
    assert stats["detections_per_image"]["min"] >= 10
    assert 11 <= stats["detections_per_image"]["median"] <= 15
    assert 0.35 <= stats["score_percentiles"]["p50"] <= 0.55
    assert 0.05 <= stats["scene_part_share"] <= 0.2


def test_annotator_uniqueness_on_a_hand_made_scene() -> None:
    T = annotator.Thing
    things = [
        T(1, "cup", "red", -0.2, 0.3, 0.04),
        T(2, "cup", "red", 0.0, 0.3, 0.04),
        T(3, "cup", "blue", 0.2, 0.3, 0.04),
        T(4, "bowl", "white", 0.0, 0.45, 0.07),
    ]
    assert annotator.resolve(things, {"kind": "name", "category": "cup", "colour": "blue"}) == [3]
    assert annotator.resolve(things, {"kind": "name", "category": "cup", "colour": "red"}) == [1, 2]
    assert annotator.resolve(
        things, {"kind": "ordinal", "category": "cup", "colour": None, "from": "left", "index": 1}
    ) == [2]
    bowl = {"kind": "name", "category": "bowl", "colour": None}
    assert annotator.resolve(
        things,
        {
            "kind": "relation",
            "category": "cup",
            "colour": None,
            "relation": "front_of",
            "landmark": bowl,
        },
    ) == [2]
    descs = annotator.descriptions(things, things[1])
    assert descs and all(annotator.resolve(things, d) == [2] for d in descs)


def test_preview_writes_a_png(sim_built: Path, tmp_path: Path) -> None:
    from vgpi.cli import main

    out = tmp_path / "sheet.png"
    assert (
        main(["preview", str(sim_built), "--split", "test-h", "--n", "2", "--out", str(out)]) == 0
    )
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.slow
def test_full_scale_statistics(tmp_path: Path) -> None:
    from vgpi.boxes import box_area
    from vgpi.sim import build_sim

    folder = build_sim(tmp_path / "full", seed=0, scale=1.0)
    m = hf.read_manifest(folder)
    assert m["configs"]["test-h"] == {"test": 212} and m["configs"]["test-r"] == {"test": 180}
    assert m["configs"]["test-e"] == {"test": 136}
    scenes = hf.read_scenes(folder, with_images=False, with_depth=False)
    objects = {
        sub: np.mean([len(s.objects) for s in scenes.values() if s.subset == sub])
        for sub in ("test-h", "test-r", "test-e")
    }
    for sub, target in (("test-h", 11.4), ("test-r", 7.4), ("test-e", 7.5)):
        assert abs(objects[sub] - target) / target < 0.1, (sub, objects[sub])
    area = {
        e: np.concatenate(
            [box_area(s.objects.boxes) for s in scenes.values() if s.environment == e]
        ).mean()
        for e in ("env1", "env2")
    }
    assert 2.5 <= area["env2"] / area["env1"] <= 3.5
