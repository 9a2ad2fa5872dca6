"""Drawing of the manipulator for ``render_mode="rgb_array"`` and ``"human"`` (needs matplotlib)."""

from __future__ import annotations

import numpy as np

from ffsm_gym.dynamics import ChainModel


class Renderer:
    """Draws the base, the links, the reference pose as a ghost, and the time, in the CoM frame."""

    def __init__(self, model: ChainModel, human: bool = False, size_px: int = 400) -> None:
        try:
            import matplotlib

            if not human:
                matplotlib.use("Agg", force=False)
            import matplotlib.pyplot as plt
        except ImportError as exc:  # pragma: no cover - depends on the installation
            raise ImportError("rendering needs matplotlib: pip install 'ffsm-gym[plot]'") from exc
        self._plt = plt
        self._model = model
        self._human = human
        self._fig = plt.figure(figsize=(size_px / 100, size_px / 100), dpi=100)
        self._ax = self._fig.add_axes((0.15, 0.12, 0.8, 0.83))
        reach = float(model.joint_spans.sum() + model.params.base.length)
        self._ax.set_xlim(-reach, reach)
        self._ax.set_ylim(-reach, reach)
        self._ax.set_aspect("equal")
        self._ax.set_xlabel("x [m]")
        self._ax.set_ylabel("y [m]")
        (self._ghost,) = self._ax.plot([], [], "o--", color="0.7", lw=3, label="reference")
        (self._arm,) = self._ax.plot([], [], "o-", color="tab:blue", lw=4, label="manipulator")
        (self._base,) = self._ax.fill([], [], color="tab:gray", alpha=0.8)
        self._text = self._ax.text(0.02, 0.95, "", transform=self._ax.transAxes)
        self._ax.legend(loc="lower right", fontsize=8)
        if human:
            plt.ion()
            self._fig.show()

    def _base_outline(self, q: np.ndarray) -> np.ndarray:
        centre = self._model.joint_positions(q)[0]
        half = self._model.params.base.length / 2
        c, s = np.cos(q[0]), np.sin(q[0])
        corners = np.array([[-half, -half], [half, -half], [half, half], [-half, half]])
        return centre + corners @ np.array([[c, s], [-s, c]])

    def draw(self, q: np.ndarray, qr: np.ndarray, t: float) -> np.ndarray | None:
        """Draw state ``q`` and reference ``qr`` [rad] at time ``t`` [s]; return RGB pixels or ``None``."""
        for line, angles in ((self._arm, q), (self._ghost, qr)):
            pts = self._model.joint_positions(angles)[1:]
            line.set_data(pts[:, 0], pts[:, 1])
        self._base.set_xy(self._base_outline(q))
        self._text.set_text(f"t = {t:6.3f} s")
        self._fig.canvas.draw()
        if self._human:
            self._fig.canvas.flush_events()
            return None
        return np.asarray(self._fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Close the figure."""
        self._plt.close(self._fig)
