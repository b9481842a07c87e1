"""The sensor view of the crankshaft: a 60−2 crank wheel and a one-edge cam wheel."""

from __future__ import annotations

import numpy as np

from .params import Sensors


class CrankWheel:
    """Tooth and cam edge angles over one 720° cycle.

    Tooth numbering: 0 is the first tooth after the gap; a revolution has
    ``teeth - missing_teeth`` edges, at ``first_tooth_deg + k * 360/teeth`` (degrees after TDC
    of cylinder 1). The cam gives one edge per cycle at ``cam_edge_deg``.
    """

    def __init__(self, sensors: Sensors):
        self.sensors = sensors
        self.pitch_deg = 360.0 / sensors.teeth
        self.edges_per_rev = sensors.teeth - sensors.missing_teeth
        k = np.arange(self.edges_per_rev)
        rev = (sensors.first_tooth_deg + k * self.pitch_deg) % 360.0
        angles = np.concatenate((rev, rev + 360.0))
        ids = np.concatenate((k, k))
        order = np.argsort(angles, kind="stable")
        self.tooth_deg = angles[order]  # 0..720, sorted
        self.tooth_id = ids[order]
        self.cam_deg = sensors.cam_edge_deg

    def edges_between(self, start_deg: float, stop_deg: float) -> tuple[np.ndarray, np.ndarray]:
        """Tooth edges with absolute angle in (start_deg, stop_deg]: (angles, tooth ids).

        Angles are absolute (cumulative) crank angles; ``stop_deg - start_deg`` <= 720.
        """
        base = np.floor(start_deg / 720.0) * 720.0
        a = np.concatenate((self.tooth_deg, self.tooth_deg + 720.0)) + base
        ids = np.concatenate((self.tooth_id, self.tooth_id))
        sel = (a > start_deg) & (a <= stop_deg)
        return a[sel], ids[sel]

    def cam_between(self, start_deg: float, stop_deg: float) -> np.ndarray:
        base = np.floor(start_deg / 720.0) * 720.0
        a = np.array([self.cam_deg, self.cam_deg + 720.0]) + base
        return a[(a > start_deg) & (a <= stop_deg)]
