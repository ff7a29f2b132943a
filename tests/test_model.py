"""RobotModel dynamics: structure, consistency, agreement with independent implementations."""

import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from autarep_hw import RobotModel, load_robot
from autarep_hw.errors import RobotFileError, RobotFileWarning
from tests.conftest import DATA, random_pose
from tests.dynamics_reference import DHReference


def test_mass_matrix_symmetric_positive_definite(autarep: RobotModel, rng) -> None:
    for _ in range(50):
        m = autarep.mass_matrix(random_pose(autarep, rng))
        np.testing.assert_allclose(m, m.T, atol=1e-12)
        assert np.linalg.eigvalsh(m).min() > 1e-4


def test_mdot_minus_2c_is_skew_symmetric(autarep: RobotModel, rng) -> None:
    h = 1e-6
    for _ in range(20):
        q, qd = random_pose(autarep, rng), rng.normal(size=autarep.nq)
        m_dot = (autarep.mass_matrix(q + h * qd) - autarep.mass_matrix(q - h * qd)) / (2 * h)
        n = m_dot - 2 * autarep.coriolis_matrix(q, qd)
        np.testing.assert_allclose(n, -n.T, atol=1e-7)
        assert np.abs(m_dot).max() > 1e-3          # the check is not vacuous


def test_inverse_forward_round_trip(autarep: RobotModel, rng) -> None:
    for _ in range(20):
        q, qd, qdd = random_pose(autarep, rng), rng.normal(size=5), rng.normal(size=5)
        tau = autarep.inverse_dynamics(q, qd, qdd)
        np.testing.assert_allclose(autarep.forward_dynamics(q, qd, tau), qdd, atol=1e-9)
        expected = (autarep.mass_matrix(q) @ qdd + autarep.coriolis_matrix(q, qd) @ qd
                    + autarep.gravity(q))
        np.testing.assert_allclose(tau, expected, atol=1e-9)


def test_gravity_is_gradient_of_potential_energy(autarep: RobotModel, rng) -> None:
    h = 1e-6
    for _ in range(20):
        q = random_pose(autarep, rng)
        u = autarep.potential_energy
        grad = [(u(q + h * e) - u(q - h * e)) / (2 * h) for e in np.eye(autarep.nq)]
        np.testing.assert_allclose(autarep.gravity(q), grad, atol=1e-6)


def test_planar_two_link_matches_closed_form(rng) -> None:
    robot = load_robot(DATA / "planar2.toml")
    m1, m2, l1, lc1, lc2, i1, i2, g = 2.0, 1.5, 1.0, 0.4, 0.3, 0.3, 0.15, 9.81
    for _ in range(10):
        q, qd = rng.uniform(-3, 3, 2), rng.normal(size=2)
        c2, s2 = np.cos(q[1]), np.sin(q[1])
        d11 = m1 * lc1**2 + m2 * (l1**2 + lc2**2 + 2 * l1 * lc2 * c2) + i1 + i2
        d12 = m2 * (lc2**2 + l1 * lc2 * c2) + i2
        d22 = m2 * lc2**2 + i2
        h = -m2 * l1 * lc2 * s2
        c = np.array([[h * qd[1], h * (qd[0] + qd[1])], [-h * qd[0], 0.0]])
        grav = np.array([(m1 * lc1 + m2 * l1) * g * np.cos(q[0]) + m2 * lc2 * g * np.cos(q.sum()),
                         m2 * lc2 * g * np.cos(q.sum())])
        np.testing.assert_allclose(robot.mass_matrix(q), [[d11, d12], [d12, d22]], atol=1e-12)
        np.testing.assert_allclose(robot.coriolis_matrix(q, qd), c, atol=1e-12)
        np.testing.assert_allclose(robot.gravity(q), grav, atol=1e-12)


@pytest.mark.parametrize("name", ["textbook_standard.toml", "textbook_modified.toml",
                                  "../../autarep_hw/robots/autarep.toml"])
def test_dh_loader_matches_independent_dynamics(name: str, rng) -> None:
    path = DATA / name
    robot, reference = load_robot(path), DHReference(path)
    for _ in range(10):
        q, qd = random_pose(robot, rng), rng.normal(size=robot.nq)
        np.testing.assert_allclose(robot.mass_matrix(q), reference.mass_matrix(q), atol=1e-10)
        np.testing.assert_allclose(robot.gravity(q), reference.gravity(q), atol=1e-10)
        np.testing.assert_allclose(robot.coriolis_matrix(q, qd),
                                   reference.coriolis_matrix(q, qd), atol=1e-6)


def test_standard_and_modified_files_differ() -> None:
    # the same numbers read in the two conventions are two different robots
    q = np.full(4, 0.3)
    std = load_robot(DATA / "textbook_standard.toml").mass_matrix(q)
    mod = load_robot(DATA / "textbook_modified.toml").mass_matrix(q)
    assert np.abs(std - mod).max() > 1e-3


def test_built_in_urdf_and_dh_agree(autarep: RobotModel, rng) -> None:
    urdf = load_robot(Path(autarep.source).with_suffix(".urdf"))
    assert urdf.joint_names == autarep.joint_names == ["waist", "shoulder", "elbow",
                                                       "wrist_pitch", "wrist_roll"]
    for attr in ("lower", "upper", "torque_limit"):
        np.testing.assert_allclose(getattr(urdf, attr), getattr(autarep, attr))
    np.testing.assert_allclose(urdf.pin_model.armature, autarep.pin_model.armature)
    np.testing.assert_allclose(urdf.drive.coulomb_nm, autarep.drive.coulomb_nm)
    np.testing.assert_allclose(urdf.drive.viscous_nm_s, autarep.drive.viscous_nm_s)
    np.testing.assert_array_equal(urdf.drive.encoder_counts_per_rev,
                                  autarep.drive.encoder_counts_per_rev)
    for _ in range(10):
        q, qd = random_pose(autarep, rng), rng.normal(size=5)
        np.testing.assert_allclose(urdf.mass_matrix(q), autarep.mass_matrix(q), atol=1e-9)
        np.testing.assert_allclose(urdf.coriolis_matrix(q, qd), autarep.coriolis_matrix(q, qd),
                                   atol=1e-9)
        np.testing.assert_allclose(urdf.gravity(q), autarep.gravity(q), atol=1e-9)


def test_armature_is_in_the_mass_matrix(autarep: RobotModel) -> None:
    q = np.zeros(5)
    bare = autarep.pin_model.copy()
    bare.armature[:] = 0
    diff = autarep.mass_matrix(q) - RobotModel(bare, autarep.drive, "bare").mass_matrix(q)
    np.testing.assert_allclose(diff, np.diag(autarep.pin_model.armature), atol=1e-12)


def test_clones_own_their_data(autarep: RobotModel) -> None:
    other = autarep.clone()
    assert other.data is not autarep.data
    np.testing.assert_allclose(other.gravity(np.zeros(5)), autarep.gravity(np.zeros(5)))


BAD_LINK = """convention = "standard"
[[link]]
name = "arm"
a = 0.1
alpha = 0.0
d = 0.0
mass = {mass}
com = [0.0, 0.0, 0.0]
inertia = {inertia}
lower = -1.0
upper = 1.0
torque_limit = 5.0
{extra}
"""


@pytest.mark.parametrize(("mass", "inertia", "extra", "message"), [
    ("-1.0", "[0.01, 0.01, 0.01, 0.0, 0.0, 0.0]", "", "link 'arm': mass must be ≥ 0"),
    ("1.0", "[0.01, 0.01, -0.01, 0.0, 0.0, 0.0]", "", "link 'arm': inertia is not positive semi"),
    ("1.0", "[0.01, 0.01, 0.01, 0.02, 0.0, 0.0]", "", "link 'arm': inertia is not positive semi"),
    ("1.0", "[0.01, 0.01, inf, 0.0, 0.0, 0.0]", "", "key 'inertia' must be a finite number"),
    ("0.0", "[0.0, 0.0, 0.0, 0.0, 0.0, 0.0]", "", "joint 'arm' moves no inertia"),
    ("1.0", "[0.01, 0.01, 0.01, 0.0, 0.0, 0.0]", "colour = 1", "unknown key 'colour'"),
    ("1.0", "[0.01, 0.01]", "", "key 'inertia' must be a list of 6"),
    ("nan", "[0.01, 0.01, 0.01, 0.0, 0.0, 0.0]", "", "key 'mass' must be a finite number"),
])
def test_bad_dh_file_names_file_and_link(tmp_path, mass, inertia, extra, message) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(BAD_LINK.format(mass=mass, inertia=inertia, extra=extra))
    with pytest.raises(RobotFileError, match=message) as info:
        load_robot(path)
    assert str(path) in str(info.value)


def test_missing_key_and_missing_file(tmp_path) -> None:
    path = tmp_path / "short.toml"
    path.write_text(BAD_LINK.format(mass="1.0", inertia="[1,1,1,0,0,0]", extra="")
                    .replace("torque_limit = 5.0\n", ""))
    with pytest.raises(RobotFileError, match="link 'arm': missing key 'torque_limit'"):
        load_robot(path)
    with pytest.raises(RobotFileError, match="not found"):
        load_robot(tmp_path / "nope.urdf")
    (tmp_path / "broken.toml").write_text("convention = ")
    with pytest.raises(RobotFileError, match=r"broken\.toml: cannot read"):
        load_robot(tmp_path / "broken.toml")


def test_bad_urdf_names_link(tmp_path, autarep: RobotModel) -> None:
    text = Path(autarep.source).with_suffix(".urdf").read_text()
    bad = tmp_path / "neg.urdf"
    bad.write_text(text.replace('<mass value="0.7"/>', '<mass value="-0.7"/>'))
    with pytest.raises(RobotFileError, match="link 'link_elbow': mass must be ≥ 0"):
        load_robot(bad)
    (tmp_path / "junk.urdf").write_text("<robot><link></robot>")
    with pytest.raises(RobotFileError, match=r"junk\.urdf: malformed URDF"):
        load_robot(tmp_path / "junk.urdf")


def test_nonlinear_effects_is_c_qd_plus_g(autarep: RobotModel, rng) -> None:
    for _ in range(10):
        q, qd = random_pose(autarep, rng), rng.normal(size=5)
        expected = autarep.coriolis_matrix(q, qd) @ qd + autarep.gravity(q)
        np.testing.assert_allclose(autarep.nonlinear_effects(q, qd), expected, atol=1e-10)


def test_terms_are_the_model_at_one_state_and_stay_valid(autarep: RobotModel, rng) -> None:
    q, qd = random_pose(autarep, rng), rng.normal(size=5)
    terms = autarep.terms(q, qd)
    other = autarep.clone()
    np.testing.assert_allclose(terms.mass, other.mass_matrix(q), atol=1e-12)
    np.testing.assert_allclose(terms.coriolis, other.coriolis_matrix(q, qd), atol=1e-12)
    np.testing.assert_allclose(terms.gravity, other.gravity(q), atol=1e-12)
    np.testing.assert_allclose(terms.nonlinear, other.nonlinear_effects(q, qd), atol=1e-10)
    kept = [a.copy() for a in terms]
    autarep.terms(q + 0.3, -qd)                   # the next period's terms leave these alone
    for a, b in zip(terms, kept, strict=True):
        np.testing.assert_array_equal(a, b)


def test_pinocchio_returns_new_arrays(autarep: RobotModel) -> None:
    # RobotModel hands Pinocchio's results out without copying; this is why that is safe
    q, qd = np.zeros(5), np.ones(5)
    m1 = autarep.mass_matrix(q)
    m1_before = m1.copy()
    autarep.mass_matrix(q + 0.5)
    autarep.coriolis_matrix(q + 0.5, qd)
    np.testing.assert_array_equal(m1, m1_before)
    assert not np.shares_memory(autarep.gravity(q), autarep.data.g)


@pytest.mark.parametrize("name", ["puma560.toml", "textbook_standard.toml",
                                  "textbook_modified.toml"])
def test_dh_loader_matches_robotics_toolbox(name: str) -> None:
    """Corke's Robotics Toolbox (the conventions' own reference) computed M, C q̇, g and inverse
    dynamics at seeded states with large velocities; its answers are stored as test data
    (tests/data/toolbox_reference.py regenerates them), so every run checks against them.
    puma560.toml is the toolbox's Puma 560 as written: a massless link 1 whose inertia breaks
    the triangle inequality loads (with a warning), as it does in the toolbox and Pinocchio."""
    reference = json.loads((DATA / "toolbox_reference.json").read_text())["robots"][name]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        robot = load_robot(DATA / name)
    unphysical = {str(w.message).split("'")[1] for w in caught
                  if issubclass(w.category, RobotFileWarning)}
    assert unphysical == ({"j1", "j3"} if name == "puma560.toml" else set())
    assert len(reference) >= 4
    for state in reference:
        q, qd, qdd = (np.array(state[k]) for k in ("q", "qd", "qdd"))
        np.testing.assert_allclose(robot.mass_matrix(q), state["mass_matrix"], atol=1e-10)
        np.testing.assert_allclose(robot.coriolis_matrix(q, qd) @ qd, state["coriolis_qd"],
                                   atol=1e-9)
        np.testing.assert_allclose(robot.gravity(q), state["gravity"], atol=1e-10)
        np.testing.assert_allclose(robot.inverse_dynamics(q, qd, qdd),
                                   state["inverse_dynamics"], atol=1e-9)


def test_a_physical_inertia_loads_without_a_warning(tmp_path) -> None:
    path = tmp_path / "ok.toml"
    path.write_text(BAD_LINK.format(mass="0.0", inertia="[0.0, 0.01, 0.01, 0.0, 0.0, 0.0]",
                                    extra=""))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert load_robot(path).nq == 1      # massless, a thin rod's semi-definite inertia


def test_shipped_urdf_is_generated_from_the_dh_file(autarep: RobotModel) -> None:
    from autarep_hw.urdf import to_urdf
    urdf = Path(autarep.source).with_suffix(".urdf")
    assert urdf.read_text() == to_urdf(autarep.pin_model, autarep.drive), \
        "the DH file changed: regenerate the URDF (command in autarep_hw/urdf.py)"
