"""N copies of the robot stepped together by ``mujoco.rollout`` on a persistent thread pool.

All per-env work happens in MuJoCo's C++ threads: the Python side only fills one control array
and reads one state array per control step, so there is no per-env Python loop on the hot path.
The state of env i is the row ``state[i]`` (mjSTATE_FULLPHYSICS: time, qpos, qvel, ...);
resetting an env is writing its row.
"""

from __future__ import annotations

import copy
import os

import mujoco
import numpy as np
from mujoco import rollout

from hopftrack.robot import Robot

_SPEC = mujoco.mjtState.mjSTATE_FULLPHYSICS


def default_threads() -> int:
    return max(1, min(2, os.cpu_count() or 1))


class BatchedPhysics:
    def __init__(self, robot: Robot, num_envs: int, nthread: int | None = None):
        self.robot = robot
        self.model = robot.model
        self.num_envs = num_envs
        self.nthread = default_threads() if nthread is None else nthread
        m = self.model
        self.nstate = mujoco.mj_stateSize(m, _SPEC)
        self.substeps = robot.substeps
        self.state = np.zeros((num_envs, self.nstate))
        self.sensordata = np.zeros((num_envs, m.nsensordata))
        self._out_state = np.zeros((num_envs, self.substeps, self.nstate))
        self._out_sensor = np.zeros((num_envs, self.substeps, m.nsensordata))
        self._control = np.zeros((num_envs, self.substeps, m.nu))
        self.models = [m] * num_envs  # one MjModel per env (the randomisation gives each its own copy)
        pool_threads = self.nthread if num_envs > 1 and self.nthread > 1 else 0
        self._pool = rollout.Rollout(nthread=pool_threads)
        self._datas = [mujoco.MjData(m) for _ in range(max(1, pool_threads))]
        self._scratch = self._datas[0]
        self._qpos = slice(1, 1 + m.nq)
        self._qvel = slice(1 + m.nq, 1 + m.nq + m.nv)

    def own_models(self) -> list:
        """Gives each env its own copy of the model (randomised dynamics, its own terrain): the
        per-env models, made once."""
        if self.num_envs > 1 and self.models[0] is self.models[1]:
            self.models = [copy.copy(self.model) for _ in range(self.num_envs)]
        elif self.num_envs == 1 and self.models[0] is self.model:
            self.models = [copy.copy(self.model)]
        return self.models

    # -- views -------------------------------------------------------------------------------
    @property
    def qpos(self) -> np.ndarray:
        return self.state[:, self._qpos]

    @property
    def qvel(self) -> np.ndarray:
        return self.state[:, self._qvel]

    @property
    def substep_sensordata(self) -> np.ndarray:
        """(num_envs, substeps, nsensordata) the sensors after each physics step of the last
        control step (after a reset: the reset state's, repeated)."""
        return self._out_sensor

    @property
    def controls(self) -> np.ndarray:
        """(num_envs, nu): the actuator controls of the last control step (the position targets)."""
        return self._control[:, -1]

    @property
    def time(self) -> np.ndarray:
        return self.state[:, 0]

    # -- stepping ----------------------------------------------------------------------------
    def set_state(self, rows: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> None:
        """Writes qpos/qvel of the given env rows (time 0) and recomputes their sensors."""
        rows = np.flatnonzero(rows) if np.asarray(rows).dtype == bool else np.asarray(rows)
        m, d = self.model, self._scratch
        for k, i in enumerate(rows):  # resets only: not on the per-step hot path
            d.qpos[:] = qpos[k]
            d.qvel[:] = qvel[k]
            d.time = 0.0
            d.ctrl[:] = 0.0
            d.qacc_warmstart[:] = 0.0
            mujoco.mj_forward(m, d)
            mujoco.mj_getState(m, d, self.state[i], _SPEC)
            self.sensordata[i] = d.sensordata
            self._out_sensor[i] = d.sensordata

    def step(self, joint_targets: np.ndarray) -> None:
        """One control step: holds the position targets (num_envs, 12, canonical order) for
        ``substeps`` physics steps. Afterwards ``state`` and ``sensordata`` are those of the
        last substep."""
        self._control[:, :, self.robot.actuator] = joint_targets[:, None, :]
        self._pool.rollout(
            self.models, self._datas, self.state, self._control,
            nstep=self.substeps, state=self._out_state, sensordata=self._out_sensor,
            skip_checks=True,
        )
        self.state[:] = self._out_state[:, -1]
        self.sensordata[:] = self._out_sensor[:, -1]

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __del__(self):  # pragma: no cover - interpreter shutdown order
        try:
            self.close()
        except Exception:
            pass
