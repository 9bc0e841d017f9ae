"""One epoch of GET / SET training over a set of (image, instruction, box) triplets.

Batches hold a few images with up to `per_image` of each image's instructions: the CNN runs once
per image and its proposal tokens serve all of that image's instructions.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import torch
from torch.nn import functional as F

from vgpi.model import InstructionTable, Scene
from vgpi.models.get import Grounder, _box_targets, scene_proposals


@dataclass(frozen=True)
class TrainConfig:
    lr: float = 1e-3
    weight_decay: float = 0.01
    per_image: int = 48  # instructions drawn per image and epoch
    batch_samples: int = 128  # instructions per optimiser step (whole images are kept together)
    refine_weight: float = 1.0
    word_dropout: float = (
        0.1  # share of instruction words replaced by <unk> (robustness to new words)
    )
    seed: int = 0


def rows_for_role(table: InstructionTable, role: str) -> InstructionTable:
    """Pick rows for GET; place rows that name their reference box for SET."""
    if role == "pick":
        return table.select(table.action == "pick")
    return table.select((table.action == "place") & ~np.isnan(table.reference_box).any(1))


def train_epoch(
    model: Grounder,
    table: InstructionTable,
    scenes: dict[str, Scene],
    config: TrainConfig,
    step: int = 0,
) -> dict:
    """One pass over the images of `table` (each with up to `per_image` instructions); returns stats."""
    t0 = time.perf_counter()
    role = model.config.role
    table = rows_for_role(table, role)
    rng = np.random.default_rng([config.seed, step])
    if not hasattr(model, "optimizer"):
        model.optimizer = torch.optim.AdamW(
            model.net.parameters(), lr=config.lr, weight_decay=config.weight_decay
        )
    opt = model.optimizer
    images = np.unique(table.image_id.astype(str))
    rng.shuffle(images)
    by_image = table.rows_by_image()
    model.net.train()
    losses, used, skipped = [], 0, 0

    def batches():
        batch: list[str] = []
        count = 0
        for image_id in images:
            batch.append(image_id)
            count += min(len(by_image[image_id]), config.per_image)
            if count >= config.batch_samples:
                yield batch
                batch, count = [], 0
        if batch:
            yield batch

    for batch_images in batches():
        props, tokens, targets, deltas = [], [], [], []
        for image_id in batch_images:
            scene = scenes[image_id]
            rows = by_image[image_id]
            if len(rows) > config.per_image:
                rows = rng.choice(rows, config.per_image, replace=False)
            boxes = scene_proposals(scene)
            tgt = [
                _box_targets(
                    role,
                    boxes,
                    table.box[r],
                    table.reference_box[r],
                    scene.width,
                    scene.height,
                    model.config.min_target_iou,
                )
                for r in rows
            ]
            keep = [k for k, (t, _) in enumerate(tgt) if t >= 0]
            skipped += len(rows) - len(keep)
            if not keep:
                continue
            _, p, bias = model.proposal_tokens(scene)
            n = len(keep)
            props.append((p, n, bias))
            tokens += [str(table.text[rows[k]]) for k in keep]
            targets.append(torch.tensor([tgt[k][0] for k in keep]))
            deltas.append(torch.from_numpy(np.stack([tgt[k][1] for k in keep])))
        if not props:
            continue
        pmax = max(p.shape[0] for p, _, _ in props)
        prop_batch = torch.cat(
            [F.pad(p, (0, 0, 0, pmax - p.shape[0]))[None].expand(n, -1, -1) for p, n, _ in props]
        )
        pad_batch = torch.cat(
            [(torch.arange(pmax) >= p.shape[0])[None].expand(n, -1) for p, n, _ in props]
        )
        bias_batch = None
        if props[0][2] is not None:
            bias_batch = torch.cat(
                [
                    F.pad(b, (0, pmax - b.shape[1], 0, pmax - b.shape[1]))[None].expand(
                        n, -1, -1, -1
                    )
                    for _, n, b in props
                ]
            )
        text, text_pad = model.text_inputs(tokens, config.word_dropout, rng)
        target = torch.cat(targets)
        delta = torch.cat(deltas)
        logits, refine = model.net(prop_batch, pad_batch, text, text_pad, bias_batch)
        loss = F.cross_entropy(logits, target)
        chosen = refine[torch.arange(len(target)), target]
        loss = loss + config.refine_weight * F.smooth_l1_loss(chosen, delta)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.net.parameters(), 1.0)
        opt.step()
        losses.append(float(loss.detach()))
        used += len(target)
    return {
        "loss": float(np.mean(losses)) if losses else float("nan"),
        "samples": used,
        "skipped": skipped,
        "images": len(images),
        "seconds": time.perf_counter() - t0,
    }
