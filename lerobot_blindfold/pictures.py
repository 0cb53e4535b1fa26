"""Picture sheets people can read: panels in a grid, each column captioned, images scaled up without blur.

Used by ``lerobot-blindfold-demo`` and the examples: a 64-pixel game frame is unreadable at its own size, and a
panel without a caption leaves the reader to guess which side is the dataset's and which the operator's.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from PIL import Image, ImageDraw, ImageFont

GAP, PAD = 8, 6


def sheet(rows: Sequence[Sequence[np.ndarray | Image.Image]], captions: Sequence[str], title: str | None = None,
          min_side: int = 192, row_labels: Sequence[str] | None = None) -> Image.Image:
    """Rows of panels (all of one size) scaled up by a whole factor to at least ``min_side`` pixels, a caption
    above each column, an optional title line and a label left of each row."""
    if not rows or not rows[0]:
        raise ValueError("sheet() needs at least one row of panels")
    if len(captions) != len(rows[0]):
        raise ValueError(f"{len(captions)} captions for {len(rows[0])} columns")
    images = [[p if isinstance(p, Image.Image) else Image.fromarray(np.asarray(p)) for p in row] for row in rows]
    w, h = images[0][0].size
    k = max(1, -(-min_side // min(w, h)))  # ceil: whole-pixel blocks (NEAREST) keep sprites sharp
    pw, ph = w * k, h * k
    font = ImageFont.load_default(size=max(14, min(22, pw // 14)))
    line = font.getbbox("Ag")[3] + PAD
    top = (line if title else 0) + 2 * line  # room for a two-line caption
    left = (max(font.getlength(t) for t in row_labels) + 2 * PAD) if row_labels else 0
    cols = len(images[0])
    out = Image.new("RGB", (int(left) + cols * pw + (cols - 1) * GAP, top + len(images) * (ph + GAP) - GAP),
                    "white")
    draw = ImageDraw.Draw(out)
    if title:
        draw.text((PAD, PAD // 2), title, fill="black", font=font)
    for c, caption in enumerate(captions):
        x = int(left) + c * (pw + GAP)
        draw.multiline_text((x + PAD // 2, top - 2 * line + PAD // 2), _wrap(caption, font, pw - PAD),
                            fill="black", font=font, spacing=2)
    for r, row in enumerate(images):
        y = top + r * (ph + GAP)
        if row_labels:
            draw.text((PAD, y + ph // 2 - line // 2), row_labels[r], fill="black", font=font)
        for c, panel in enumerate(row):
            if panel.size != (w, h):
                raise ValueError(f"panel ({r}, {c}) is {panel.size}, the first is {(w, h)}: one size for all")
            out.paste(panel.convert("RGB").resize((pw, ph), Image.NEAREST), (int(left) + c * (pw + GAP), y))
    return out


def _wrap(text: str, font: ImageFont.FreeTypeFont, width: float) -> str:
    """``text`` broken into at most two lines that fit ``width`` (the rest cut with an ellipsis)."""
    words, lines = text.split(), [""]
    for word in words:
        trial = f"{lines[-1]} {word}".strip()
        if font.getlength(trial) <= width or not lines[-1]:
            lines[-1] = trial
        elif len(lines) < 2:
            lines.append(word)
        else:
            lines[-1] = lines[-1].rstrip() + "..."
            break
    return "\n".join(lines)
