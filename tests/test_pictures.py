"""Picture sheets: panels scaled up sharply by a whole factor, a caption over each column, a label by each row."""

from __future__ import annotations

import numpy as np
import pytest

from lerobot_blindfold.pictures import sheet


def test_panels_are_scaled_by_a_whole_factor_and_captioned() -> None:
    rng = np.random.default_rng(0)
    a, b = (rng.integers(0, 255, (64, 64, 3), dtype=np.uint8) for _ in range(2))
    out = np.asarray(sheet([[a, b]], ["recorded", "operator sees"], title="a title", row_labels=["step 0"]))
    white = (out == 255).all(axis=2)
    rows, cols = np.nonzero(~white)
    # the panels: 64 px scaled by 3 (>= 192) with nearest-neighbour, so each pixel is a 3x3 block of its colour
    top = next(r for r in range(out.shape[0]) if (out[r] == a[0, 0]).all(axis=1).sum() >= 3 and not white[r].all()
               and (out[r:r + 192, :] != 255).any())
    found = [(r, c) for r in range(out.shape[0] - 191) for c in range(out.shape[1] - 191)
             if (out[r:r + 192:3, c:c + 192:3] == a).all()][:1]
    assert found, "panel a not found scaled x3"
    r, c = found[0]
    assert (out[r:r + 192, c:c + 192] == np.repeat(np.repeat(a, 3, 0), 3, 1)).all()
    assert top <= r
    assert (~white[:r]).any()  # captions and title drawn above the panels
    assert (~white[r:r + 192, :c]).any()  # the row label left of them
    assert rows.max() < out.shape[0] and cols.max() < out.shape[1]


def test_mismatched_captions_or_sizes_are_refused() -> None:
    a = np.zeros((64, 64, 3), np.uint8)
    with pytest.raises(ValueError, match="1 captions for 2 columns"):
        sheet([[a, a]], ["one"])
    with pytest.raises(ValueError, match=r"panel \(0, 1\) is \(32, 32\), the first is \(64, 64\)"):
        sheet([[a, np.zeros((32, 32, 3), np.uint8)]], ["a", "b"])
