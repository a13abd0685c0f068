"""What a saved figure drew, read back from its pixels."""

from pathlib import Path

import matplotlib.colors
import matplotlib.image
import numpy as np


def drawn_pixels(path: Path, color: str) -> int:
    """How many pixels of a PNG carry one colour ("C0", "C1", ...: matplotlib's cycle), within 2%
    per channel. A figure's lines, points and error bars show up in their colours and blank axes
    in none, so a test can tell "drew each curve" from "wrote a file"."""
    image = matplotlib.image.imread(path)[..., :3]
    target = np.array(matplotlib.colors.to_rgb(color))
    return int((np.abs(image - target).max(axis=-1) < 0.02).sum())
