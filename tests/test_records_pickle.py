"""The column-wise writer of the official `.pth` records, against the standard library's pickler."""

import pickle
from pathlib import Path

import numpy as np
import pytest
import torch

from vgpi.formats.instructions_io import file_names, official_records, write_instructions
from vgpi.formats.pth import load_pth
from vgpi.formats.records_pickle import PLACEHOLDER, records_pickle
from vgpi.model import InstructionTable


def fresh(text: str) -> str:
    """An equal string that is its own object (pickle shares objects, not values)."""
    return (text + ".")[:-1]


def stdlib_bytes(names: list[str], code: np.ndarray, boxes: np.ndarray, texts: list[str]) -> bytes:
    rows = [
        [names[k], PLACEHOLDER, b, fresh(t), PLACEHOLDER]
        for k, b, t in zip(code.tolist(), boxes.tolist(), texts)
    ]
    return pickle.dumps(rows, protocol=2)


def ours(names: list[str], code: np.ndarray, boxes: np.ndarray, texts: list[str]) -> bytes:
    texts = np.array(texts, object)
    return b"".join(bytes(p) for p in records_pickle(names, code, boxes, texts))


# 0, 1 and 2 rows; the batch edges at 1000 rows; memo indices past 256 and 65,536; 2 chunks
@pytest.mark.parametrize("n", [0, 1, 2, 3, 999, 1000, 1001, 2001, 60_001])
def test_bytes_equal_the_standard_pickler(n: int) -> None:
    rng = np.random.default_rng(n)
    image_ids = rng.integers(0, max(1, n // 40), n)
    # names in first-row order, as file_names gives them; one non-ASCII
    order = {}
    for i in image_ids.tolist():
        order.setdefault(i, len(order))
    names = [f"{i:04d}.png" if i else "é.png" for i in order]
    code = np.array([order[i] for i in image_ids.tolist()], np.int64)
    boxes = (rng.random((n, 4)) * 300).astype(np.float32).astype(np.float64)
    texts = [("pick the rëd cup " * int(rng.integers(0, 3))) + f"#{i}" for i in range(n)]
    assert ours(names, code, boxes, texts) == stdlib_bytes(names, code, boxes, texts)


def test_names_out_of_first_row_order_are_refused() -> None:
    with pytest.raises(ValueError, match="first row"):
        ours(["a.png", "b.png"], np.array([1, 0]), np.zeros((2, 4)), ["x", "y"])


def test_real_table_equals_official_records_and_torch_reads_it(
    real_dir: Path, tmp_path: Path
) -> None:
    from vgpi.formats.official import read_detections
    from vgpi.generators.preprocess import SceneInput
    from vgpi.generators.registry import get_generator

    dets = read_detections(
        real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    )
    scenes = [SceneInput(f"ENV1/{k}", 372, 216, d) for k, d in sorted(dets.items())[:60]]
    table = get_generator("gvcci").generate(scenes)
    (get_path, set_path) = write_instructions(table, tmp_path / "g.pth")
    for path, action in ((get_path, "pick"), (set_path, "place")):
        part = table.select(table.action == action)
        expected = official_records(part)
        assert load_pth(path) == expected == torch.load(path, weights_only=True)
        names, code = file_names(part.image_id)
        body = stdlib_bytes(names, code, part.box.astype(np.float64), part.text.tolist())
        assert body in path.read_bytes()  # the object's pickle, byte for byte
    assert expected[0][0] == sorted(dets)[0]  # "0000.png": ENV1/0000.png keeps its suffix


def test_an_empty_table_writes_an_empty_list(tmp_path: Path) -> None:
    (path,) = write_instructions(InstructionTable.empty(), tmp_path / "e.pth")
    assert path.name == "e_get.pth"
    assert load_pth(path) == [] == torch.load(path, weights_only=True)
