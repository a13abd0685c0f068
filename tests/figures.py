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


def colormap_shares(path: Path, cmap: str = "viridis", stride: int = 3) -> tuple[float, float]:
    """Of a PNG's pixels (every ``stride``-th each way): the share that carry a colour of
    ``cmap`` (within 2% per channel), and the share of its most frequent colour. Heatmap panels
    that drew their grids fill much of a figure with many colours; blank panels leave only the
    colour bar's strip, and constant grids one colour over most of the figure."""
    image = matplotlib.image.imread(path)[::stride, ::stride, :3].reshape(-1, 1, 3)
    colours = matplotlib.colormaps[cmap](np.linspace(0, 1, 256))[None, :, :3]
    distance = np.abs(image - colours).max(axis=-1)  # (pixels, 256)
    near = distance.min(axis=-1) < 0.02
    counts = np.bincount(distance.argmin(axis=-1)[near], minlength=256)
    return float(near.mean()), float(counts.max() / len(near))
