"""Pretrained grounding models from Hugging Face `transformers` behind vgpi's grounding interface:
`vgpi eval --model hf:<folder or hub id>`. The adapter is chosen from the checkpoint's
`config.model_type`; nothing is downloaded unless the id is not a local folder and the hub is
reachable (vgpi's tests build tiny random models from configs; no real weights were run here).

Supported now (`AutoModelForZeroShotObjectDetection`), pre- and post-processed as their model
cards document: Grounding DINO and MM-Grounding-DINO (lower-case text ending in ".",
`post_process_grounded_object_detection`, the highest-scoring box for the phrase); OWLv2 and
OWL-ViT (the instruction as the one text query; OWLv2 pads images to a square, so its boxes are
scaled to the padded size, then clipped); Kosmos-2 (`Kosmos2ForConditionalGeneration`: the
prompt `<grounding><phrase> {instruction}</phrase>`, greedy generation of the location tokens,
`post_process_generation`'s first entity box, normalised to the image as the model card scales it);
Florence-2 (`Florence2ForConditionalGeneration`, native in transformers 5: the phrase-grounding
task token `<CAPTION_TO_PHRASE_GROUNDING>` before the instruction, beam search with 3 beams as the
model card runs it, `post_process_generation`'s first box of the phrase, in pixels). With `snap`,
the answer moves to the detector proposal that overlaps it most, as GET chooses among proposals.
"""

from __future__ import annotations

import io
import json
import time
from pathlib import Path

import numpy as np

from vgpi.boxes import box_iou
from vgpi.errors import VgpiError
from vgpi.model import Scene

ADAPTERS = {
    "grounding-dino": "grounding-dino",
    "mm-grounding-dino": "grounding-dino",
    "owlv2": "owl",
    "owlvit": "owl",
    "kosmos-2": "kosmos-2",
    "florence2": "florence-2",
}
FLORENCE2_TASK = "<CAPTION_TO_PHRASE_GROUNDING>"


def grounding_dino_text(text: str) -> str:
    """The model card's text format: lower case, ending with a period."""
    t = " ".join(text.lower().split()).rstrip(".")
    return t + "."


def best_box(boxes: np.ndarray, scores: np.ndarray, width: int, height: int) -> np.ndarray:
    """The highest-scoring box, clipped to the image; the whole image when there is none."""
    boxes = np.asarray(boxes, np.float64).reshape(-1, 4)
    scores = np.asarray(scores, np.float64).reshape(-1)
    if len(boxes) == 0:
        return np.array([0.0, 0.0, width, height])
    b = boxes[int(np.argmax(scores))].copy()
    b[[0, 2]] = np.clip(b[[0, 2]], 0, width)
    b[[1, 3]] = np.clip(b[[1, 3]], 0, height)
    return b


def florence2_box(processor, decoded: str, width: int, height: int) -> np.ndarray:
    """The first box Florence-2's phrase grounding names in its generated text (pixels, by the
    processor's own post-processing), the whole image when it names none."""
    parsed = processor.post_process_generation(
        decoded, task=FLORENCE2_TASK, image_size=(width, height)
    )[FLORENCE2_TASK]
    boxes = np.asarray(parsed["bboxes"], np.float64).reshape(-1, 4)
    return best_box(boxes[:1], np.ones(min(len(boxes), 1)), width, height)


def snap_to_proposal(box: np.ndarray, proposals: np.ndarray) -> np.ndarray:
    """The proposal that overlaps `box` most (the box itself when there is no proposal)."""
    if len(proposals) == 0:
        return np.asarray(box, np.float64)
    iou = box_iou(np.asarray(box, np.float64)[None], np.asarray(proposals, np.float64))[0]
    return np.asarray(proposals[int(np.argmax(iou))], np.float64)


def _weights_sha256(folder: Path) -> str | None:
    from vgpi.formats.hf import sha256_file

    files = sorted(folder.glob("*.safetensors")) + sorted(folder.glob("*.bin"))
    if not files:
        return None
    if len(files) == 1:
        return sha256_file(files[0])
    import hashlib

    h = hashlib.sha256()
    for f in files:
        h.update(f"{f.name}:{sha256_file(f)}\n".encode())
    return h.hexdigest()


class HFGrounder:
    """A `transformers` grounding model answering one box per instruction."""

    def __init__(
        self,
        spec: str,
        device: str = "cpu",
        snap: bool = False,
        trust_remote_code: bool = False,
    ) -> None:
        try:
            from transformers import AutoConfig
        except ImportError:
            raise VgpiError("hf: models need the `transformers` package") from None
        self.path = spec
        local = Path(spec).is_dir()
        if local and not (Path(spec) / "config.json").is_file():
            raise VgpiError(f"hf:{spec}: a folder without config.json (save_pretrained writes one)")
        try:
            config = AutoConfig.from_pretrained(
                spec, local_files_only=local, trust_remote_code=trust_remote_code
            )
        except ValueError as exc:
            if "trust_remote_code" in str(exc):
                raise VgpiError(
                    f"hf:{spec}: the model needs its own code; pass --trust-remote-code if you trust it"
                ) from None
            raise VgpiError(
                f"hf:{spec}: not a transformers checkpoint ({str(exc)[:120]})"
            ) from None
        except OSError as exc:
            raise VgpiError(
                f"hf:{spec}: cannot read the checkpoint ({str(exc).splitlines()[0][:160]})"
            ) from None
        kind = ADAPTERS.get(config.model_type)
        if kind is None:
            raise VgpiError(
                f"hf:{spec}: model_type {config.model_type!r} has no adapter; "
                f"supported: {', '.join(sorted(ADAPTERS))}"
            )
        from transformers import AutoModelForZeroShotObjectDetection, AutoProcessor

        self.processor = AutoProcessor.from_pretrained(spec, local_files_only=local)
        if kind == "kosmos-2":
            from transformers import Kosmos2ForConditionalGeneration as Model
        elif kind == "florence-2":
            from transformers import Florence2ForConditionalGeneration as Model
        else:
            Model = AutoModelForZeroShotObjectDetection
        self.model = Model.from_pretrained(spec, local_files_only=local).eval()
        self.device = device
        self.model.to(device)
        self.snap = snap
        self.needs_proposals = snap
        self.kind = kind
        self.model_type = config.model_type
        self.name = f"hf:{Path(spec).name if local else spec}"
        self.identity = {
            "name": self.name,
            "label": self.name,
            "kind": "hf",
            "model_type": config.model_type,
            "revision": getattr(config, "_commit_hash", None),
            "sha256": _weights_sha256(Path(spec)) if local else None,
            "snap_to_proposal": snap,
        }

    def grounding_dino(self, image, prompt: str) -> dict:
        """Grounding DINO's post-processed output for one image and prompt (boxes in pixels)."""
        return self.grounding_dino_batch(image, [prompt])[0]

    batch_size: int = 8  # prompts of one image answered in one forward pass

    def grounding_dino_batch(self, image, prompts: list[str]) -> list[dict]:
        """Grounding DINO's outputs for several prompts on one image, one forward pass: the image
        is preprocessed once, the prompts tokenised together (a list handed to the processor
        would be read as one prompt's candidate labels)."""
        import torch

        pixels = self.processor.image_processor(images=image, return_tensors="pt")
        text = self.processor.tokenizer(prompts, padding=True, return_tensors="pt")
        n = len(prompts)
        inputs = {
            **{k: v.to(self.device) for k, v in text.items()},
            **{k: v.to(self.device).expand(n, *v.shape[1:]) for k, v in pixels.items()},
        }
        with torch.no_grad():
            raw = self.model(**inputs)
        return self.processor.post_process_grounded_object_detection(
            raw,
            inputs["input_ids"],
            threshold=0.0,
            text_threshold=0.0,
            target_sizes=[(image.height, image.width)] * n,
        )

    def _owl(self, image, text: str, scene: Scene) -> dict:
        """OWLv2 / OWL-ViT with the instruction as the one text query."""
        import torch

        inputs = self.processor(
            text=[[" ".join(text.split())]], images=image, return_tensors="pt", truncation=True
        )
        inputs = {n: v.to(self.device) if hasattr(v, "to") else v for n, v in inputs.items()}
        with torch.no_grad():
            raw = self.model(**inputs)
        side = max(scene.width, scene.height)  # OWLv2 pads to a square before resizing
        size = (side, side) if self.model_type == "owlv2" else (scene.height, scene.width)
        post = getattr(self.processor, "post_process_grounded_object_detection", None) or (
            self.processor.post_process_object_detection
        )
        return post(raw, threshold=0.0, target_sizes=[size])[0]

    def _kosmos2(self, image, text: str, scene: Scene) -> np.ndarray:
        """Kosmos-2's box for the phrase (pixels), the whole image when it names none."""
        import torch

        prompt = f"<grounding><phrase> {' '.join(text.split())}</phrase>"
        inputs = self.processor(text=prompt, images=image, return_tensors="pt")
        inputs = {n: v.to(self.device) if hasattr(v, "to") else v for n, v in inputs.items()}
        with torch.no_grad():
            ids = self.model.generate(
                pixel_values=inputs["pixel_values"],
                input_ids=inputs["input_ids"],
                attention_mask=inputs["attention_mask"],
                image_embeds=None,
                image_embeds_position_mask=inputs["image_embeds_position_mask"],
                use_cache=True,
                max_new_tokens=8,  # <object> <patch_index_a> <patch_index_b> </object> and slack
                do_sample=False,
            )
        decoded = self.processor.batch_decode(ids, skip_special_tokens=False)[0]
        _, entities = self.processor.post_process_generation(decoded)
        boxes = [b for _, _, bs in entities for b in bs]
        if not boxes:
            return np.array([0.0, 0.0, scene.width, scene.height])
        x1, y1, x2, y2 = boxes[0]
        return best_box(
            np.array([[x1 * scene.width, y1 * scene.height, x2 * scene.width, y2 * scene.height]]),
            np.ones(1),
            scene.width,
            scene.height,
        )

    def _florence2(self, image, text: str, scene: Scene) -> np.ndarray:
        """Florence-2's phrase-grounding box (pixels), the whole image when it names none."""
        import torch

        inputs = self.processor(
            text=FLORENCE2_TASK + " ".join(text.split()), images=image, return_tensors="pt"
        )
        with torch.no_grad():
            ids = self.model.generate(
                input_ids=inputs["input_ids"].to(self.device),
                pixel_values=inputs["pixel_values"].to(self.device, self.model.dtype),
                max_new_tokens=64,  # the phrase and a few boxes of four location tokens
                num_beams=3,
                do_sample=False,
            )
        decoded = self.processor.batch_decode(ids, skip_special_tokens=False)[0]
        return florence2_box(self.processor, decoded, scene.width, scene.height)

    def predict(self, scene: Scene, texts: list[str]) -> np.ndarray:
        from PIL import Image

        with Image.open(io.BytesIO(scene.read_image_bytes())) as im:
            image = im.convert("RGB")
        boxes = [self._answer(image, texts[k : k + self.batch_size], scene)
                 for k in range(0, len(texts), self.batch_size)]  # fmt: skip
        out = np.asarray([b for part in boxes for b in part], np.float64).reshape(-1, 4)
        if self.snap:
            out = np.array([snap_to_proposal(b, scene.detections.boxes) for b in out])
        return out

    def _answer(self, image, texts: list[str], scene: Scene) -> list[np.ndarray]:
        """One box per instruction (pixels): Grounding DINO answers the batch in one pass."""
        if self.kind == "grounding-dino":
            found = self.grounding_dino_batch(image, [grounding_dino_text(t) for t in texts])
        elif self.kind == "owl":
            found = [self._owl(image, t, scene) for t in texts]
        else:
            answer = self._kosmos2 if self.kind == "kosmos-2" else self._florence2
            return [answer(image, t, scene) for t in texts]
        return [
            best_box(r["boxes"].cpu().numpy(), r["scores"].cpu().numpy(), scene.width, scene.height)
            for r in found
        ]

    # --- the trainable-model protocol (`vgpi.models`): Grounding DINO fine-tuned in the loop ---
    lr: float = 1e-5  # AdamW on every weight: a pretrained model's fine-tuning rate
    batch_pairs: int = 4  # (image, instruction) pairs an optimiser step

    def train_epoch(self, table, scenes: dict, config, step: int = 0) -> dict:
        """One pass over the pick instructions of `table`: Grounding DINO's own detection loss
        (Hungarian-matched classification, L1 and GIoU) with the instruction as the text and its
        box as the one target."""
        import torch
        from PIL import Image

        if self.kind != "grounding-dino":
            raise VgpiError(f"{self.name}: fine-tuning is implemented for Grounding DINO only")
        t0 = time.perf_counter()
        table = table.select(table.action == "pick")
        rng = np.random.default_rng([config.seed, step])
        if not hasattr(self, "optimizer"):
            self.optimizer = torch.optim.AdamW(self.model.parameters(), lr=self.lr)
        pairs = []
        for image_id, rows in sorted(table.rows_by_image().items()):
            if len(rows) > config.per_image:
                rows = rng.choice(rows, config.per_image, replace=False)
            pairs += [(image_id, int(r)) for r in rows]
        order = rng.permutation(len(pairs))
        self.model.train()
        losses = []
        for start in range(0, len(order), self.batch_pairs):
            batch = [pairs[k] for k in order[start : start + self.batch_pairs]]
            images, texts, labels = [], [], []
            for image_id, r in batch:
                scene = scenes[image_id]
                with Image.open(io.BytesIO(scene.read_image_bytes())) as im:
                    images.append(im.convert("RGB"))
                texts.append(grounding_dino_text(str(table.text[r])))
                x1, y1, x2, y2 = (float(v) for v in table.box[r])
                w, h = scene.width, scene.height
                box = [(x1 + x2) / 2 / w, (y1 + y2) / 2 / h, (x2 - x1) / w, (y2 - y1) / h]
                labels.append(
                    {
                        "class_labels": torch.tensor([0], device=self.device),
                        "boxes": torch.tensor([box], dtype=torch.float32, device=self.device),
                    }
                )
            inputs = self.processor(images=images, text=texts, return_tensors="pt", padding=True)
            inputs = {n: v.to(self.device) if hasattr(v, "to") else v for n, v in inputs.items()}
            loss = self.model(**inputs, labels=labels).loss
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), 0.1)
            self.optimizer.step()
            losses.append(float(loss.detach()))
        self.model.eval()
        return {
            "loss": float(np.mean(losses)) if losses else float("nan"),
            "samples": len(pairs),
            "skipped": 0,
            "images": len({i for i, _ in pairs}),
            "seconds": time.perf_counter() - t0,
        }

    def save_checkpoint(self, path, **meta) -> Path:
        """A `save_pretrained` folder (model and processor, `vgpi.json` with the loop's record)
        at `path` without its suffix: `vgpi eval --model hf:FOLDER` reads it back."""
        import shutil

        folder = Path(path).with_suffix("")
        tmp = folder.with_name(folder.name + ".partial")
        shutil.rmtree(tmp, ignore_errors=True)
        self.model.save_pretrained(tmp)
        self.processor.save_pretrained(tmp)
        (tmp / "vgpi.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
        shutil.rmtree(folder, ignore_errors=True)
        tmp.rename(folder)
        return folder
