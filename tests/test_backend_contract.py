import pytest

from autarep_hw.backend import open_backend
from tests.backend_contract import Factory, check_lifecycle

BACKEND_FACTORIES: dict[str, Factory] = {
    "sim": lambda: open_backend("sim"),
    "sim-500Hz-noisy": lambda: open_backend("sim", rate_hz=500,
                                            plant={"noise_rad": 1e-4, "seed": 3}),
}


@pytest.mark.parametrize("name", sorted(BACKEND_FACTORIES))
def test_backend_contract(name: str) -> None:
    check_lifecycle(BACKEND_FACTORIES[name])

