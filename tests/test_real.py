"""The real ENV1 material of the official release (../shared/vgpi-real), read in full."""

from pathlib import Path

import numpy as np

from vgpi.formats.official import read_attribute_vocab, read_detections


def test_real_env1_detections_read_in_full(real_dir: Path) -> None:
    dets = read_detections(
        real_dir / "env1" / "ENV1_train_train_pseudo_split0_detection_results.pth"
    )
    assert len(dets) == 540
    assert sum(len(d) for d in dets.values()) == 7281
    counts = np.array([len(d) for d in dets.values()])
    # the README says 10-19 per image; 20 images hold 20-27 (95th percentile 19)
    assert counts.min() == 10 and counts.max() == 27 and np.percentile(counts, 95) == 19
    names = (real_dir / "env1" / "ENV1_train_train_imagelist_split0.txt").read_text().split()
    assert sorted(dets) == sorted(names)
    boxes = np.concatenate([d.boxes for d in dets.values()])
    assert (
        (boxes[:, 0] < boxes[:, 2]).all()
        and (boxes[:, 2] <= 372).all()
        and (boxes[:, 3] <= 216).all()
    )


def test_attribute_vocabulary(real_dir: Path) -> None:
    vocab = read_attribute_vocab(real_dir / "attributes_vocab.txt")
    assert len(vocab) == 400 and vocab[0] == "gray"
