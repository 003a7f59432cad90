"""Write every message's JSON Schema into docs/protocol.md: `python -m taskctl.link.schema_doc`.

The schemas come from the Structs of taskctl.link.schemas (`schemas.json_schemas()`); each one
goes in a ```json block between `<!-- json-schema: NAME -->` and `<!-- /json-schema -->`
in the doc. `--check` changes nothing and exits 1 when the doc is out of date (CI and
tests/integration/test_protocol_doc.py check that it is not).
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

from taskctl.link.schemas import json_schemas

DOC = Path(__file__).resolve().parents[2] / "docs" / "protocol.md"
BLOCK = re.compile(
    r"(?P<open><!-- json-schema: (?P<name>[\w-]+) -->\n)(?P<body>.*?)"
    r"(?P<close><!-- /json-schema -->)",
    re.DOTALL,
)


def render(schema: dict[str, Any]) -> str:
    """One schema as the doc shows it: a ```json block, one line per key and per property."""

    def compact(value: object) -> str:
        return json.dumps(value, ensure_ascii=False)

    lines = []
    for key, value in schema.items():
        if key in ("properties", "$defs"):
            items = [f"    {compact(k)}: {compact(v)}" for k, v in value.items()]
            lines.append(f"  {compact(key)}: {{\n" + ",\n".join(items) + "\n  }")
        else:
            lines.append(f"  {compact(key)}: {compact(value)}")
    return "```json\n{\n" + ",\n".join(lines) + "\n}\n```\n"


def documented(text: str) -> dict[str, dict[str, Any]]:
    """The schemas written in the doc's marked blocks, by message name."""
    out: dict[str, dict[str, Any]] = {}
    for block in BLOCK.finditer(text):
        body = re.fullmatch(r"```json\n(.*)\n```\n", block["body"], re.DOTALL)
        out[block["name"]] = json.loads(body.group(1)) if body else {}
    return out


def update(text: str) -> str:
    """`text` with every marked block holding the code's schema; KeyError for an unknown name."""
    schemas = json_schemas()
    missing = set(schemas) - {b["name"] for b in BLOCK.finditer(text)}
    if missing:
        raise KeyError(f"no <!-- json-schema: NAME --> block for {', '.join(sorted(missing))}")
    return BLOCK.sub(lambda b: b["open"] + render(schemas[b["name"]]) + b["close"], text)


def main(argv: list[str] | None = None) -> int:
    """Rewrite the doc's schema blocks (or, with --check, say whether they are current)."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--doc", type=Path, default=DOC, help=f"default: {DOC}")
    parser.add_argument("--check", action="store_true", help="exit 1 if the doc is out of date")
    args = parser.parse_args(argv)
    text = args.doc.read_text(encoding="utf-8")
    try:
        new = update(text)
    except KeyError as exc:
        print(f"{args.doc}: {exc.args[0]}", file=sys.stderr)
        return 2
    if args.check:
        if new != text:
            print(f"{args.doc}: JSON schemas out of date; run python -m taskctl.link.schema_doc")
            return 1
        return 0
    if new != text:
        args.doc.write_text(new, encoding="utf-8")
        print(f"wrote {args.doc}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
