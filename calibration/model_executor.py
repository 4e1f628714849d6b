"""The `model` calibration executor: runs drawn from an existing model file's Gaussians.

Why: a dry run of the whole campaign pipeline (run engine, fit, model write) and a check that N
runs recover a known model, with no robot and no physics world. Named `model` in
`calibration.runner.EXECUTOR_TABLE`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from calibration.fit import RunRecord
from calibration.runner import ExecutorOptions, RunExecutor
from groundstation.errors import BadInput


@dataclass(frozen=True)
class ModelExecutor:
    """Draws runs from an existing model's Gaussians: a dry run of the whole pipeline (and a check
    that a campaign of N runs recovers a known model) without a robot or a physics world."""

    primitive: str
    mean: tuple[float, ...]
    cov: tuple[tuple[float, ...], ...]
    robot_mean: tuple[float, ...] = (0.0, 0.0, 0.0)
    robot_cov: tuple[tuple[float, ...], ...] = ((0.0,) * 3,) * 3
    failure_rate: float = 0.0
    rotation: str = "cw"        # the model's sense: a run records sign * file theta (calibration/fit.py)

    def __call__(self, run_index: int, seed: int) -> RunRecord:
        rng = np.random.default_rng(seed)
        if rng.random() < self.failure_rate:
            return RunRecord(run_index, seed, None, ok=False, reason="tracking failure (simulated)")
        d = rng.multivariate_normal(self.mean, self.cov, method="eigh")
        r = rng.multivariate_normal(self.robot_mean, self.robot_cov, method="eigh")
        d[2] *= -1.0 if self.rotation == "cw" else 1.0     # continuous, counter-clockwise positive
        return RunRecord(run_index, seed, (float(d[0]), float(d[1]), float(d[2])),
                         (float(r[0]), float(r[1]), float(r[2])))


def model_factory(opts: ExecutorOptions) -> RunExecutor:
    from groundstation.planning.model_file import read_model_file

    m = read_model_file(opts.model or "paper")
    p = m.primitives.get(opts.primitive)
    if p is None or p.displacement is None:
        raise BadInput(f"model {opts.model or 'paper'} has no gaussian entry for {opts.primitive}; "
                       f"choose a primitive it has ({', '.join(m.primitives)})")
    rob = p.robot_end
    return ModelExecutor(opts.primitive, tuple(p.displacement.mean), tuple(map(tuple, p.displacement.cov)),
                         tuple(rob.mean) if rob else (0.0, 0.0, 0.0),
                         tuple(map(tuple, rob.cov)) if rob else ((0.0,) * 3,) * 3,
                         float(opts.params.get("failure_rate", 0.0)), rotation=str(p.extra.get("rotation", "cw")))
