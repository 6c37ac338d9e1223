"""Shared by the benchmark scripts: the machine's CPU name and writing a table into
benchmarks/README.md between ``<!-- NAME -->`` and ``<!-- /NAME -->`` markers."""

from __future__ import annotations

import re
from pathlib import Path

from hint.machine import cpu_name

README = Path(__file__).with_name("README.md")
__all__ = ["README", "cpu_name", "write_section"]


def write_section(marker: str, table: str, intro: str = "") -> None:
    """Replace the text between the markers; append ``intro`` + a new section if absent."""
    text = README.read_text()
    block = f"<!-- {marker} -->\n{table}\n<!-- /{marker} -->"
    pattern = rf"<!-- {marker} -->.*?<!-- /{marker} -->"
    if re.search(pattern, text, flags=re.S):
        text = re.sub(pattern, lambda _: block, text, flags=re.S)
    else:
        text = text.rstrip() + "\n\n" + intro + block + "\n"
    README.write_text(text)
    print(f"updated {README}")
