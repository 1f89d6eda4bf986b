"""Constants the browser app keeps in step with the server: the legend's colour stops must be
the ones the preview PNGs are rendered with, or the legend would misread the heatmap."""

from __future__ import annotations

import re
from pathlib import Path

from app.core.preview import VIRIDIS

COLORS_TS = Path(__file__).resolve().parents[2] / "frontend" / "src" / "map" / "colors.ts"


def test_the_legend_uses_the_preview_pngs_colour_stops():
    source = COLORS_TS.read_text()
    block = re.search(r"export const VIRIDIS[^=]*=\s*\[(.*?)\];", source, re.S)
    assert block, f"no VIRIDIS table in {COLORS_TS}"
    stops = [
        [int(c, 16) for c in triple]
        for triple in re.findall(r"\[\s*0x(\w+),\s*0x(\w+),\s*0x(\w+)\s*\]", block.group(1))
    ]
    assert stops == VIRIDIS.tolist()
