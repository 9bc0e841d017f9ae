"""The `vgpi` command line: one sub-command per verb, heavy imports only inside each verb."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

EXAMPLES = {
    "build": "vgpi build  (VGPI-Sim)   |   vgpi build --source ~/VGPI --out vgpi-data/vgpi-1.0.0",
    "preview": "vgpi preview vgpi-data/vgpi-sim-1.0.0 --split test-h --out sheet.png",
    "validate": "vgpi validate vgpi-data/vgpi-1.0.0",
    "info": "vgpi info vgpi-data/vgpi-sim-1.0.0 --real ENV1_train_train_pseudo_split0_detection_results.pth",
    "export": "vgpi export vgpi-data/vgpi-1.0.0 --config test-h --format ofa --out Test-H.tsv",
}


def _cmd_build(args: argparse.Namespace) -> int:
    if args.source is None:
        from vgpi.sim import SIM_VERSION, build_sim

        out = build_sim(args.out, args.seed, args.scale, args.version or SIM_VERSION)
    else:
        from vgpi.build import DATASET_VERSION, build_official

        out = build_official(args.source, args.out, args.version or DATASET_VERSION)
    print(out)
    return 0


def _cmd_preview(args: argparse.Namespace) -> int:
    from vgpi.preview import contact_sheet, write_png

    print(write_png(contact_sheet(args.path, args.split, args.n), args.out))
    return 0


def _cmd_validate(args: argparse.Namespace) -> int:
    from vgpi.validate import validate_path

    problems = validate_path(args.path)
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"{args.path}: {len(problems)} problem(s)", file=sys.stderr)
        return 1
    print(f"{args.path}: ok")
    return 0


def _cmd_info(args: argparse.Namespace) -> int:
    from vgpi.info import dataset_info, format_info

    info = dataset_info(args.path, args.real)
    print(json.dumps(info, indent=2) if args.json else format_info(info))
    return 0


def _cmd_export(args: argparse.Namespace) -> int:
    from vgpi.formats import hf

    table = hf.read_instructions(args.path, args.config)
    scenes = hf.read_scenes(args.path, with_images=args.format == "ofa", with_depth=False)
    if args.format == "ofa":
        from vgpi.formats.ofa import write_ofa_tsv

        write_ofa_tsv(args.out, table, lambda k: scenes[k].read_image_bytes())
    else:
        from vgpi.formats.coco import write_coco_json

        write_coco_json(args.out, table, scenes, hf.split_name(args.config))
    print(args.out)
    return 0


def make_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="vgpi", description="Build, validate and score VGPI visual-grounding splits."
    )
    sub = parser.add_subparsers(dest="command", required=True)

    def add(name: str, help_text: str):
        return sub.add_parser(
            name, help=help_text, description=help_text, epilog=f"example: {EXAMPLES[name]}"
        )

    p = add("build", "Build a versioned dataset folder (Hugging Face parquet + card + manifest).")
    p.add_argument(
        "--source", type=Path, help="folder of the official VGPI release (default: build VGPI-Sim)"
    )
    p.add_argument("--out", type=Path, help="output folder (default: $VGPI_HOME or ./vgpi-data)")
    p.add_argument("--version", help="dataset version X.Y.Z written into the manifest")
    p.add_argument("--seed", type=int, default=0, help="VGPI-Sim: the seed of every scene")
    p.add_argument("--scale", type=float, default=1.0, help="VGPI-Sim: multiply every split's size")
    p.set_defaults(func=_cmd_build)

    p = add("preview", "Draw a contact sheet of scenes with boxes and instructions (PNG).")
    p.add_argument("path", type=Path)
    p.add_argument(
        "--split",
        required=True,
        help="an instruction config (test-h, ...) or a scenes split / subset",
    )
    p.add_argument("--n", type=int, default=8, help="number of images")
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=_cmd_preview)

    p = add("validate", "Check a built folder or an official release folder; list every problem.")
    p.add_argument("path", type=Path)
    p.set_defaults(func=_cmd_validate)

    p = add("info", "Rows per config, objects per image, instruction lengths, box areas.")
    p.add_argument("path", type=Path)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.add_argument(
        "--real", type=Path, help="a real detection .pth to set beside the dataset's detections"
    )
    p.set_defaults(func=_cmd_info)

    p = add("export", "Write one config as OFA TSV (official 5 columns) or COCO-style refs JSON.")
    p.add_argument("path", type=Path)
    p.add_argument("--config", required=True, help="test-h, test-r, test-e, train-env1, ...")
    p.add_argument("--format", choices=("ofa", "coco"), required=True)
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(func=_cmd_export)
    return parser


def main(argv: list[str] | None = None) -> int:
    from vgpi.errors import VgpiError

    args = make_parser().parse_args(argv)
    try:
        return args.func(args)
    except VgpiError as exc:
        print(f"vgpi {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
