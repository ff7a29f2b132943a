"""The contract every backend must pass. Backends join by adding a factory to BACKEND_FACTORIES
in tests/test_backend_contract.py; each factory returns a freshly opened backend."""

from collections.abc import Callable

import numpy as np
import pytest

from autarep_hw.backend import Backend, JointState
from autarep_hw.errors import BackendStateError, LimitError

Factory = Callable[[], Backend]


def check_lifecycle(make: Factory) -> None:
    with make() as arm:
        state = arm.read()
        assert isinstance(state, JointState)
        n = len(arm.joint_names)
        assert state.q.shape == state.qd.shape == (n,)
        assert state.q.dtype == state.qd.dtype == np.float64
        assert np.all(np.isfinite(state.q)) and not state.status.enabled
        with pytest.raises(BackendStateError):
            arm.write(np.zeros(n))               # disabled
        arm.enable()
        assert arm.read().status.enabled
        t0 = arm.read().t
        for _ in range(5):
            arm.write(np.zeros(n))
        assert arm.read().t > t0
        arm.set_gripper(0.5)
        with pytest.raises(LimitError):
            arm.set_gripper(1.5)
        with pytest.raises(LimitError):
            arm.write(np.zeros(n + 1))
        with pytest.raises(LimitError):
            arm.write(np.full(n, np.nan))
        arm.disable()
        with pytest.raises(BackendStateError):
            arm.write(np.zeros(n))
    assert arm.closed
    arm.close()                                   # idempotent
    for call in (arm.read, arm.enable, lambda: arm.write(np.zeros(n))):
        with pytest.raises(BackendStateError):
            call()
