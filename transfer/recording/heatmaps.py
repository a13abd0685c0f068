"""Heatmaps of state-only rewards: grids of states over pairs of features, logged to Rerun or a PNG.

Values are standardized over each grid (a learned reward is defined only up to shift and
scale) and drawn with one fixed colour range, so that learned and true rewards, and one
iteration and the next, are comparable at a glance. In Rerun each grid is a colour-mapped
image in pixel units with its scales drawn beside it: ticks labelled with the features' values,
the features' names and a colour bar; ``transfer.heatmap``, a run's ``heatmaps.rrd`` and
``transfer.inspect`` share ``Slices.around`` (ranges from the data, the torso above the floor)
and ``GRID_SIZE``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
import torch

from envs.ant import OBSERVATION_NAMES
from transfer.errors import TransferError


class UnknownFeatureError(TransferError):
    """A state feature that is neither an index nor a name in ``OBSERVATION_NAMES``."""


DEFAULT_PAIRS = (("torso_vx", "torso_vy"), ("torso_z", "torso_vx"))
GRID_SIZE = 64
"""grid points per axis, the same for ``transfer.heatmap`` and a run's heatmaps"""
#: Physical bounds of entries whose padded range could leave them: the torso sphere (radius
#: 0.25) cannot sink into the floor, so its centre's height stays above 0.25.
LOWER_BOUNDS = {"torso_z": 0.25}
COLOR_RANGE = (-3.0, 3.0)
APP_ID = "transfer"


def feature_index(name: str) -> int:
    if name.isdigit():
        if int(name) >= len(OBSERVATION_NAMES):
            raise UnknownFeatureError(
                f"state feature {name}: the ants have {len(OBSERVATION_NAMES)} entries (0-{len(OBSERVATION_NAMES) - 1})"
            )
        return int(name)
    if name not in OBSERVATION_NAMES:
        raise UnknownFeatureError(
            f"unknown state feature {name!r}; use an index or one of {', '.join(OBSERVATION_NAMES[:27])}, ..."
        )
    return OBSERVATION_NAMES.index(name)


def standardize(grid: np.ndarray) -> np.ndarray:
    std = grid.std()
    return (grid - grid.mean()) / std if std > 0 else np.zeros_like(grid)


@dataclass
class Slices:
    """Grids of states over feature pairs, all other entries at a base state."""

    base: np.ndarray  # (obs_dim,)
    pairs: list[tuple[str, str]]
    extents: list[tuple[float, float, float, float]]  # x_min, x_max, y_min, y_max
    states: list[np.ndarray]  # (size, size, obs_dim): row i is y, column j is x

    @classmethod
    def around(cls, observations: np.ndarray, pairs, size: int = GRID_SIZE) -> Slices:
        """Ranges from the demonstrations (their span, widened by half on each side, within
        ``LOWER_BOUNDS``)."""
        flat = observations.reshape(-1, observations.shape[-1])
        base = flat.mean(0)
        extents, states = [], []
        for x_name, y_name in pairs:
            xi, yi = feature_index(x_name), feature_index(y_name)
            lo, hi = flat[:, [xi, yi]].min(0), flat[:, [xi, yi]].max(0)
            pad = 0.5 * np.maximum(hi - lo, 1e-3)
            low = [
                max(lo[k] - pad[k], LOWER_BOUNDS.get(OBSERVATION_NAMES[i], -np.inf))
                for k, i in enumerate((xi, yi))
            ]
            xs = np.linspace(low[0], hi[0] + pad[0], size)
            ys = np.linspace(low[1], hi[1] + pad[1], size)
            grid = np.broadcast_to(base, (size, size, base.size)).copy()
            grid[:, :, xi] = xs[None, :]
            grid[:, :, yi] = ys[:, None]
            extents.append((xs[0], xs[-1], ys[0], ys[-1]))
            states.append(grid)
        return cls(base, [tuple(p) for p in pairs], extents, states)

    def evaluate(self, reward: Callable[[np.ndarray], np.ndarray]) -> list[np.ndarray]:
        return [np.asarray(reward(grid), dtype=np.float64) for grid in self.states]


def net_reward(net) -> Callable[[np.ndarray], np.ndarray]:
    def reward(states: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return net(torch.as_tensor(states, dtype=torch.float32)).numpy()

    return reward


def pair_entity(pair: tuple[str, str]) -> str:
    return f"heatmaps/{pair[0]}__{pair[1]}"


KINDS = {"learned": "learned reward", "true": "true reward (state part)"}
TICKS = 5
_INK = (220, 220, 220)


def _label(value: float) -> str:
    return f"{value:.2g}" if abs(value) < 10 else f"{value:.0f}"


def log_scales(rec: rr.RecordingStream, slices: Slices) -> None:
    """What makes a bare image readable, static beside each grid (pixel units, y down): the
    frame, ticks labelled with feature values on both axes, each axis's feature name, and a
    colour bar of the fixed range with its ends and middle labelled."""
    size = slices.states[0].shape[0] if slices.states else GRID_SIZE
    for i, pair in enumerate(slices.pairs):
        x_min, x_max, y_min, y_max = slices.extents[i]
        at = np.linspace(0, size, TICKS)
        for kind in KINDS:
            root = f"{pair_entity(pair)}/{kind}"
            ticks = [[[p, size], [p, size + 1.5]] for p in at] + [[[0, p], [-1.5, p]] for p in at]
            rec.log(
                f"{root}/axes/lines",
                rr.LineStrips2D(
                    [[[0, 0], [size, 0], [size, size], [0, size], [0, 0]], *ticks],
                    colors=[_INK],
                    radii=[0.12],
                ),
                static=True,
            )
            values = [_label(v) for v in np.linspace(x_min, x_max, TICKS)] + [
                _label(v) for v in np.linspace(y_max, y_min, TICKS)
            ]
            rec.log(
                f"{root}/axes/ticks",
                rr.Points2D(
                    [[p, size + 3.5] for p in at] + [[-5.0, p] for p in at],
                    labels=values,
                    radii=[0.01],
                    colors=[_INK],
                    show_labels=True,
                ),
                static=True,
            )
            rec.log(
                f"{root}/axes/names",
                rr.Points2D(
                    [[size / 2, size + 7.5], [-5.0, -4.0]],
                    labels=[f"{pair[0]} →", f"↑ {pair[1]}"],
                    radii=[0.01],
                    colors=[_INK],
                    show_labels=True,
                ),
                static=True,
            )
            bar = np.linspace(COLOR_RANGE[1], COLOR_RANGE[0], size, dtype=np.float32)
            rec.log(
                f"{root}/colour_bar",
                rr.Transform3D(translation=[size + 4.0, 0.0, 0.0]),
                rr.DepthImage(
                    np.repeat(bar[:, None], 3, axis=1), colormap="viridis", depth_range=COLOR_RANGE
                ),
                static=True,
            )
            rec.log(
                f"{root}/colour_bar/labels",
                rr.Points2D(
                    [[6.5, 0.5], [11.5, size / 2], [6.5, size - 0.5]],
                    labels=[f"{COLOR_RANGE[1]:+g}", "0 (standardized)", f"{COLOR_RANGE[0]:+g}"],
                    radii=[0.01],
                    colors=[_INK],
                    show_labels=True,
                ),
                static=True,
            )


def log_grids(
    rec: rr.RecordingStream,
    slices: Slices,
    kind: str,
    grids: list[np.ndarray],
    static: bool = False,
) -> None:
    """Standardized grids of one ``kind`` (``learned`` or ``true``) as colour-mapped images with
    the fixed range (rows flipped: y grows upward), at the stream's current time or static."""
    for pair, grid in zip(slices.pairs, grids, strict=True):
        rec.log(
            f"{pair_entity(pair)}/{kind}",
            rr.DepthImage(
                standardize(grid)[::-1].astype(np.float32),
                colormap="viridis",
                depth_range=COLOR_RANGE,
            ),
            static=static,
        )


def log_heatmaps(
    rec: rr.RecordingStream, slices: Slices, learned: list[np.ndarray], truth: list[np.ndarray]
) -> None:
    """A finished reward's heatmaps beside the truth, with their scales, all static."""
    log_scales(rec, slices)
    log_grids(rec, slices, "true", truth, static=True)
    log_grids(rec, slices, "learned", learned, static=True)


def views(slices: Slices) -> list[rrb.Spatial2DView]:
    """One 2D view per pair and kind, framed on the grid with its axes and colour bar."""
    size = slices.states[0].shape[0] if slices.states else GRID_SIZE
    return [
        rrb.Spatial2DView(
            origin=f"{pair_entity(p)}/{kind}",
            name=f"{title}: {p[1]} vs {p[0]}",
            visual_bounds=rrb.VisualBounds2D(x_range=[-14, size + 24], y_range=[-7, size + 14]),
        )
        for p in slices.pairs
        for kind, title in KINDS.items()
    ]


def blueprint(slices: Slices, timeline: bool = True) -> rrb.Blueprint:
    """The heatmaps in a grid; ``timeline=False`` hides the time panel of a static recording."""
    return rrb.Blueprint(
        rrb.Grid(*views(slices), grid_columns=2),
        rrb.TimePanel(state="expanded" if timeline else "hidden"),
        collapse_panels=True,
    )


def save_png(
    path: Path, slices: Slices, learned: list[np.ndarray], truth: list[np.ndarray], title: str
) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = len(slices.pairs)
    figure, axes = plt.subplots(
        rows, 2, figsize=(10, 4.2 * rows), squeeze=False, layout="constrained"
    )
    for i, pair in enumerate(slices.pairs):
        for j, (label, grid) in enumerate(
            (("learned reward", learned[i]), ("true reward (state part)", truth[i]))
        ):
            ax = axes[i, j]
            image = ax.imshow(
                standardize(grid),
                origin="lower",
                extent=slices.extents[i],
                aspect="auto",
                cmap="viridis",
                vmin=COLOR_RANGE[0],
                vmax=COLOR_RANGE[1],
            )
            ax.set_xlabel(pair[0])
            ax.set_ylabel(pair[1])
            ax.set_title(label)
        figure.colorbar(image, ax=axes[i].tolist(), label="standardized reward")
    figure.suptitle(title)
    figure.savefig(path, dpi=100)
    plt.close(figure)
