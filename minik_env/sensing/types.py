"""Records returned by the camera sensors."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Detection:
    """One robot seen by an observer.

    index: index of the observed robot in the ``target_poses`` given to the sensor;
    x, y: its centre in the observer's body frame (x forward, y left), metres;
    heading: its heading relative to the observer's heading, radians in [-pi, pi);
    faces: the sides seen (1 front, 2 right, 3 back, 4 left), merged as the seed does (average of the faces).
    """

    index: int
    x: float
    y: float
    heading: float
    faces: tuple[int, ...]


@dataclass(frozen=True)
class DetectionBatch:
    """All observer/observed pairs of one time step (what the environment uses).

    seen: ``(N, N)`` bool, ``seen[i, j]`` = robot i detects robot j (diagonal False);
    rel: ``(N, N, 2)`` measured centre of j in i's body frame (only meaningful where seen);
    heading: ``(N, N)`` measured heading of j relative to i (only meaningful where seen);
    faces: ``(N, N, 4)`` bool, which of j's sides i saw.
    """

    seen: np.ndarray
    rel: np.ndarray
    heading: np.ndarray
    faces: np.ndarray

    def for_observer(self, i: int) -> list[Detection]:
        """The detections of observer i as records, in index order."""
        return [
            Detection(int(j), float(self.rel[i, j, 0]), float(self.rel[i, j, 1]), float(self.heading[i, j]),
                      tuple(int(s) + 1 for s in np.flatnonzero(self.faces[i, j])))
            for j in np.flatnonzero(self.seen[i])
        ]
