import os
import pickle
from pathlib import Path

import pytest
import torch

from vgpi.errors import FormatError, UnsafeFileError
from vgpi.formats.pth import load_pth


class RunsCode:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.mark.parametrize("zip_format", [False, True])
def test_reads_torch_saved_lists(tmp_path: Path, zip_format: bool) -> None:
    obj = {"0001.png": [["cup", [1.0, 2.0, 3.0, 4.0, 0.5]]], "x": ["a", 1, 2.5]}
    p = tmp_path / "d.pth"
    torch.save(obj, p, _use_new_zipfile_serialization=zip_format)
    assert load_pth(p) == obj == torch.load(p, weights_only=True)


def test_tensors_fall_back_to_torch(tmp_path: Path) -> None:
    p = tmp_path / "t.pth"
    torch.save({"t": torch.arange(3)}, p)
    assert load_pth(p) == {"t": [0, 1, 2]}


def test_not_a_pickle(tmp_path: Path) -> None:
    p = tmp_path / "bad.pth"
    p.write_bytes(b"this is not a pickle")
    with pytest.raises(FormatError, match=r"bad\.pth: not a readable pickle"):
        load_pth(p)


@pytest.mark.parametrize("protocol", [2, 5])
def test_code_is_refused_and_never_runs(tmp_path: Path, protocol: int) -> None:
    marker = tmp_path / "pwned"
    p = tmp_path / "evil.pth"
    p.write_bytes(pickle.dumps([RunsCode(marker)], protocol=protocol))
    with pytest.raises(
        UnsafeFileError, match=r"evil.pth: refused: the pickle asks to import (posix|os)\.system"
    ):
        load_pth(p)
    assert not marker.exists()


def test_real_detection_file_matches_torch(real_dir: Path) -> None:
    p = real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    assert load_pth(p) == torch.load(p, weights_only=True)
