"""Files other tools read: OFA's TSV and results JSON, the refer API's COCO layout."""

from __future__ import annotations

import base64
import json
from pathlib import Path

import numpy as np
import pytest

from vgpi.cli import main
from vgpi.formats import hf


def read_ofa_tsv(path: Path) -> list[tuple[str, str, str, list[float], bytes]]:
    """Parse a visual-grounding TSV the way OFA's `VisualGroundingDataset` does: five tab-separated
    columns, the box as comma-separated floats, the image base64."""
    out = []
    for line in path.read_text(encoding="utf-8").splitlines():
        uniq_id, image_id, text, region, b64 = line.rstrip("\n").split("\t")
        out.append(
            (
                uniq_id,
                image_id,
                text,
                [float(v) for v in region.strip().split(",")],
                base64.urlsafe_b64decode(b64),
            )
        )
    return out


def test_ofa_tsv_carries_vgpi_uids_and_ofa_results_join_back(
    sim_built: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "Test-E.tsv"
    assert (
        main(["export", str(sim_built), "--config", "test-e", "--format", "ofa", "--out", str(out)])
        == 0
    )
    rows = read_ofa_tsv(out)
    table = hf.read_instructions(sim_built, "test-e")
    assert [r[0] for r in rows] == list(table.uid)
    assert [r[1] for r in rows] == list(table.image_id)  # namespaced as in the build
    np.testing.assert_allclose([r[3] for r in rows], table.box, rtol=0, atol=1e-4)
    assert rows[0][4][:4] == b"\x89PNG"
    # OFA's results file: a JSON list of {"uniq_id", "box"}; perfect boxes score 100 (paper mode)
    ofa_results = tmp_path / "test_predict.json"
    ofa_results.write_text(json.dumps([{"uniq_id": r[0], "box": r[3]} for r in rows]))
    res_dir = tmp_path / "res"
    args = [
        "eval",
        "--predictions",
        str(ofa_results),
        "--data",
        str(sim_built),
        "--split",
        "test-e",
    ]
    assert main([*args, "--out", str(res_dir)]) == 0
    res = json.loads((res_dir / "results.json").read_text())["splits"]["test-e"]
    assert res["pick"]["precision@0.5"] == 1.0 and res["place"]["precision@0.5"] == 1.0


def refer_index(folder: Path) -> dict:
    """A loader written in the style of lichengunc/refer `REFER.createIndex`."""
    instances = json.loads((folder / "instances.json").read_text())
    refs = json.loads((folder / "refs.json").read_text())
    anns = {a["id"]: a for a in instances["annotations"]}
    imgs = {i["id"]: i for i in instances["images"]}
    cats = {c["id"]: c["name"] for c in instances["categories"]}
    ref_to_ann = {r["ref_id"]: anns[r["ann_id"]] for r in refs}
    sents = {s["sent_id"]: s for r in refs for s in r["sentences"]}
    sent_to_ref = {s["sent_id"]: r for r in refs for s in r["sentences"]}
    return {
        "refs": refs,
        "anns": anns,
        "imgs": imgs,
        "cats": cats,
        "ref_to_ann": ref_to_ann,
        "sents": sents,
        "sent_to_ref": sent_to_ref,
    }


@pytest.mark.parametrize("include_place", [True, False])
def test_coco_export_reads_with_a_refer_style_loader(
    sim_built: Path, tmp_path: Path, include_place: bool
) -> None:
    out = tmp_path / "test-e"
    flag = [] if include_place else ["--no-place"]
    assert (
        main(
            [
                "export",
                str(sim_built),
                "--config",
                "test-e",
                "--format",
                "coco",
                "--out",
                str(out),
                *flag,
            ]
        )
        == 0
    )
    idx = refer_index(out)
    table = hf.read_instructions(sim_built, "test-e")
    want = table.select(np.ones(len(table), bool) if include_place else table.action == "pick")
    assert len(idx["refs"]) == len(want)
    by_uid = {r["uid"]: r for r in idx["refs"]}
    for i, uid in enumerate(want.uid):
        ref = by_uid[uid]
        x, y, w, h = idx["ref_to_ann"][ref["ref_id"]]["bbox"]  # refer's getRefBox
        np.testing.assert_allclose([x, y, x + w, y + h], want.box[i], atol=1e-4)
        assert set(ref) >= {
            "ref_id",
            "ann_id",
            "image_id",
            "file_name",
            "split",
            "sent_ids",
            "sentences",
        }
        s = idx["sents"][ref["sent_ids"][0]]
        assert s["raw"] == want.text[i] and s["tokens"] and s["sent"] == " ".join(s["tokens"])
        assert (out / "images" / ref["file_name"]).read_bytes()[:4] == b"\x89PNG"
        assert idx["imgs"][ref["image_id"]]["file_name"] == ref["file_name"]
        cat = idx["cats"][ref["category_id"]]
        assert (cat == "place destination") == (want.action[i] == "place")
    assert ("place destination" in idx["cats"].values()) == include_place
