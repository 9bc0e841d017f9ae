"""Put the tables of a `vgpi reproduce` run into README.md, between their markers, with the commit
and settings that made them (`make tables`): the README's tables are never pasted by hand.

    python scripts/readme_tables.py [REPRODUCE_DIR] [README]
"""

from __future__ import annotations

import json
import re
import sys
from pathlib import Path

BLOCKS = {
    "table2": "table2.md",
    "cross_env": "cross_env.md",
    "table3": "table3.md",
    "place_k": "place_k.md",
}


def main() -> None:
    run = Path(sys.argv[1] if len(sys.argv) > 1 else "vgpi-reproduce")
    readme = Path(sys.argv[2] if len(sys.argv) > 2 else "README.md")
    meta = json.loads((run / "reproduce.json").read_text())
    seeds = sorted(run.glob("seed*/reproduce.json"))
    if seeds:  # the tables again from the seeds' result files, with the landed table code
        from vgpi.reproduce import seed_tables

        files = [Path(f) for m in seeds for f in json.loads(m.read_text())["table2_results"]]
        seed_tables(run, [int(m.parent.name[4:]) for m in seeds], files)
    commit = meta.get("commit") or "unknown commit"
    stamp = (
        f"_Written by `make tables` from `{run}` (commit {commit}, "
        f"seed {meta['seed']}{', quick' if meta['quick'] else ''}, {meta['seconds']:.0f} s)._"
    )
    text = readme.read_text(encoding="utf-8")
    for name, file in BLOCKS.items():
        body = (run / "tables" / file).read_text(encoding="utf-8").strip()
        pattern = re.compile(rf"(<!-- {name}:begin -->\n).*?(\n<!-- {name}:end -->)", re.S)
        if not pattern.search(text):
            raise SystemExit(f"{readme}: no <!-- {name}:begin --> ... <!-- {name}:end --> markers")
        text = pattern.sub(
            lambda m, body=body: m.group(1) + body + "\n\n" + stamp + m.group(2), text
        )
    readme.write_text(text, encoding="utf-8")
    print(f"{readme}: tables from {run} ({stamp})")


if __name__ == "__main__":
    main()
