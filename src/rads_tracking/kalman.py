"""Constant-velocity Kalman filter on the ball's lattice-frame (x, y) position.

State [x, y, vx, vy] (m, m/s); process noise: an unknown acceleration, constant over each step
(std ``acceleration_sigma_m_s2``); measurements are positions.
A measurement whose Mahalanobis distance to the prediction exceeds the gate is an outlier:
it is refused and counted, unless ``restart_after_outliers`` of them in a row agree with one
another (the ball was really moved: the track restarts there).  Without measurements the
track coasts on its velocity; after ``lost_after_s`` without an accepted one it is lost, and
the next measurement starts a new track.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal, Optional

import numpy as np

TrackState = Literal["lost", "tracking", "coasting"]

#: chi-square 2-dof quantile at 99.9 %: a correct measurement is refused once in a thousand
GATE_CHI2_999 = 13.8155


@dataclass(frozen=True)
class FilterConfig:
    measurement_sigma_m: float = 0.0015
    acceleration_sigma_m_s2: float = 1.0     # std of the (per step constant) acceleration, m/s^2
    initial_speed_sigma_m_s: float = 0.5
    gate_chi2: float = GATE_CHI2_999
    lost_after_s: float = 0.5
    restart_after_outliers: int = 3          # consecutive refused, mutually consistent, measurements
    restart_agreement_m: float = 0.02

    def __post_init__(self):
        for name in ("measurement_sigma_m", "acceleration_sigma_m_s2", "initial_speed_sigma_m_s", "gate_chi2",
                     "lost_after_s", "restart_agreement_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"filter {name} must be > 0, got {value}")
        if self.restart_after_outliers < 1:
            raise ValueError(f"filter restart_after_outliers must be >= 1, got {self.restart_after_outliers}")


@dataclass(frozen=True)
class FilterOutput:
    state: TrackState
    accepted: bool                       # this step's measurement updated the track
    outlier: bool                        # this step's measurement was refused by the gate
    position_m: Optional[np.ndarray]     # (2,) filtered, None when lost
    velocity_m_s: Optional[np.ndarray]   # (2,)
    position_sigma_m: Optional[float]    # sqrt of the mean position variance


class BallFilter:
    def __init__(self, config: FilterConfig = FilterConfig()):
        self.config = config
        self.mean = np.zeros(4)
        self.covariance = np.eye(4)
        self.state: TrackState = "lost"
        self.time_s: float | None = None
        self.last_accepted_s: float | None = None
        self.outliers = 0
        self._refused: list[np.ndarray] = []
        self._measurement_noise = np.eye(2) * config.measurement_sigma_m ** 2

    def reset(self) -> None:
        self.state, self.time_s, self.last_accepted_s = "lost", None, None
        self._refused.clear()

    def _start(self, measurement: np.ndarray, time_s: float) -> None:
        config = self.config
        self.mean = np.array([measurement[0], measurement[1], 0.0, 0.0])
        self.covariance = np.diag([config.measurement_sigma_m ** 2] * 2 + [config.initial_speed_sigma_m_s ** 2] * 2)
        self.state, self.time_s, self.last_accepted_s = "tracking", time_s, time_s
        self._refused.clear()

    def _predict(self, time_s: float) -> None:
        dt = time_s - self.time_s
        if dt < 0:
            raise ValueError(f"filter time went backwards: {time_s} after {self.time_s}")
        if dt > 0:
            transition = np.eye(4)
            transition[0, 2] = transition[1, 3] = dt
            q = self.config.acceleration_sigma_m_s2 ** 2   # piecewise-constant acceleration over the step
            block = q * np.array([[dt ** 4 / 4, dt ** 3 / 2], [dt ** 3 / 2, dt ** 2]])
            noise = np.zeros((4, 4))
            noise[np.ix_([0, 2], [0, 2])] = block
            noise[np.ix_([1, 3], [1, 3])] = block
            self.mean = transition @ self.mean
            self.covariance = transition @ self.covariance @ transition.T + noise
        self.time_s = time_s

    def mahalanobis_sq(self, measurement: np.ndarray) -> float:
        innovation = measurement - self.mean[:2]
        innovation_cov = self.covariance[:2, :2] + self._measurement_noise
        return float(innovation @ np.linalg.solve(innovation_cov, innovation))

    def step(self, time_s: float, measurement_m: np.ndarray | None) -> FilterOutput:
        """Advance to ``time_s`` [s] with an (x, y) measurement [m] or None (no detection)."""
        measurement = None if measurement_m is None else np.asarray(measurement_m, dtype=float)[:2]
        if self.state == "lost":
            if measurement is None:
                return FilterOutput("lost", False, False, None, None, None)
            self._start(measurement, time_s)
            return self._output(True, False)
        self._predict(time_s)
        accepted = outlier = False
        if measurement is not None:
            if self.mahalanobis_sq(measurement) <= self.config.gate_chi2:
                self._update(measurement)
                accepted = True
                self._refused.clear()
            else:
                outlier = True
                self.outliers += 1
                if self._refused and np.linalg.norm(measurement - self._refused[-1]) > self.config.restart_agreement_m:
                    self._refused.clear()
                self._refused.append(measurement)
                if len(self._refused) >= self.config.restart_after_outliers:
                    self._start(measurement, time_s)
                    return self._output(True, True)
        if accepted:
            self.state, self.last_accepted_s = "tracking", time_s
        elif time_s - self.last_accepted_s > self.config.lost_after_s:
            self.reset()
            return FilterOutput("lost", False, outlier, None, None, None)
        else:
            self.state = "coasting"
        return self._output(accepted, outlier)

    def _update(self, measurement: np.ndarray) -> None:
        innovation_cov = self.covariance[:2, :2] + self._measurement_noise
        gain = np.linalg.solve(innovation_cov, self.covariance[:2, :]).T   # P H^T S^-1
        self.mean = self.mean + gain @ (measurement - self.mean[:2])
        self.covariance = self.covariance - gain @ self.covariance[:2, :]
        self.covariance = (self.covariance + self.covariance.T) / 2

    def _output(self, accepted: bool, outlier: bool) -> FilterOutput:
        sigma = float(math.sqrt(max(np.trace(self.covariance[:2, :2]) / 2, 0.0)))
        return FilterOutput(self.state, accepted, outlier, self.mean[:2].copy(), self.mean[2:].copy(), sigma)
