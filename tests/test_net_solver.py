"""The lattice net: convergence and its failure path, energy descent, symmetry, boundaries."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import SCENES
from rads_model.lattice_model import LatticeModel
from rads_model.net_solver import NetParameters, NetSolver, NetSolverError
from rads_model.profile_solver import solve_cells
from rads_model.scene import load_scene
from rads_model.surface import SurfaceModel

PINNED = {"x_min": "pinned", "x_max": "pinned", "y_min": "pinned", "y_max": "pinned"}


def _bump(rows=9, cols=11, grow_mm=2.0):
    pitch = np.full((rows, cols), 37.0)
    pitch[rows // 2 - 1:rows // 2 + 2, cols // 2 - 1:cols // 2 + 2] += grow_mm
    return pitch


@pytest.fixture(scope="module")
def pinned_net():
    return NetSolver(9, 11, PINNED, 37.0, NetParameters(dead_band_rad=math.radians(5), gravity=1e-3))


def test_expanded_centre_buckles_and_converges_with_energy_decreasing(pinned_net):
    shape = pinned_net.solve(_bump(), start_heights_mm=-np.ones((9, 11)))
    assert shape.max_force <= 1e-8
    energies = np.array(shape.energies)
    assert np.all(np.diff(energies) <= 1e-12 * np.abs(energies[:-1]))  # every accepted step lowers E
    assert energies[-1] < energies[0]
    assert shape.heights_mm.min() < -10.0  # the 2 mm of extra pitch per centre cell goes out of plane, down
    # the free coordinates really are in equilibrium: a small random move raises the energy
    rng = np.random.default_rng(1)
    base = pinned_net.energy(_bump(), shape.positions_mm, shape.joint_offsets_mm)
    assert base == pytest.approx(shape.energy, rel=1e-12)
    for _ in range(5):
        moved = shape.positions_mm + 1e-3 * rng.standard_normal(shape.positions_mm.shape)
        bent = shape.joint_offsets_mm + 1e-3 * rng.standard_normal(shape.joint_offsets_mm.shape)
        assert pinned_net.energy(_bump(), moved, shape.joint_offsets_mm) > base  # held nodes stay on the frame
        assert pinned_net.energy(_bump(), shape.positions_mm, bent) > base


def test_symmetric_scene_gives_a_symmetric_shape():
    # a net in tension sagging under its weight has one equilibrium (a compressed one may
    # buckle into asymmetric wrinkles of lower energy, as a plate does)
    net = NetSolver(9, 11, PINNED, 37.0, NetParameters(gravity=1e-3))
    shape = net.solve(_bump(grow_mm=-0.1) - 0.1)
    assert shape.heights_mm.min() < -0.05
    z = shape.heights_mm
    assert np.allclose(z, z[::-1, :], atol=1e-5)
    assert np.allclose(z, z[:, ::-1], atol=1e-5)
    x = shape.positions_mm[..., 0]
    assert np.allclose(x + x[:, ::-1], x[0, 0] + x[0, -1], atol=1e-5)  # mirror in x about the centre


def test_pinned_sides_stay_on_the_frame(pinned_net):
    shape = pinned_net.solve(_bump(), start_heights_mm=-np.ones((9, 11)))
    frame = pinned_net.frame_mm[:99].reshape(9, 11, 3)
    for edge in (np.s_[0, :], np.s_[-1, :], np.s_[:, 0], np.s_[:, -1]):
        assert np.array_equal(shape.positions_mm[edge], frame[edge])


def test_warm_start_follows_the_previous_equilibrium(pinned_net):
    cold = pinned_net.solve(_bump(), start_heights_mm=-np.ones((9, 11)))
    again = pinned_net.solve(_bump(), previous=cold)
    assert again.iterations == 0  # already in equilibrium
    nudged = pinned_net.solve(_bump(grow_mm=2.1), previous=cold)
    assert nudged.iterations < cold.iterations
    assert nudged.heights_mm.min() < cold.heights_mm.min()  # more pitch, deeper dimple


def test_clamp_holds_a_cantilever_that_a_pin_lets_hang():
    parameters = NetParameters(gravity=1e-4)
    clamped = NetSolver(1, 5, {"x_min": "clamped"}, 37.0, parameters).solve(np.full((1, 5), 37.0))
    pinned = NetSolver(1, 5, {"x_min": "pinned"}, 37.0, parameters).solve(
        np.full((1, 5), 37.0), start_heights_mm=-np.arange(5.0)[None] * 5, max_iterations=1000)
    root_angle = math.atan2(-clamped.heights_mm[0, 1], clamped.positions_mm[0, 1, 0])
    assert 0 < root_angle < math.radians(2)  # the root tangent stays near the clamp angle (0)
    assert clamped.heights_mm[0, -1] > -20.0
    assert pinned.heights_mm[0, -1] < -140.0  # free to rotate at the pin: it hangs down (4 bars of 37 mm)


def test_a_strip_matches_the_chain_of_its_cells():
    """A 1 x 11 net between clamps reproduces the independent angle-coordinate chain (SLSQP) of
    rigid cells bending at their joints (``solve_cells``, hinges at the joints): the net's cells
    are straight and bend at their joints, so its joints are the chain's nodes and its cell
    centres the chain's markers (the clamped end cells fixed at the clamp angles)."""
    pitch = np.full(11, 37.0)
    pitch[1:10] += 4.5
    gravity, clamp = 2.6e-5, math.radians(28.0)
    net = NetSolver(1, 11, {"x_min": "clamped", "x_max": "clamped"}, 37.0,
                    NetParameters(gravity=gravity * pitch.mean(), floor_mm=0.0,
                                  clamp_angles_rad={"x_min": clamp}), end_to_end_mm=384.0)
    shape = net.solve(pitch[None], start_heights_mm=60 * np.sin(np.linspace(0, np.pi, 11))[None])
    chain = solve_cells(pitch, 384.0, 0.0, clamp, 0.0, 0.0, gravity, hinges="joints")
    x0, z0 = pitch[0] / 2 * math.cos(clamp), pitch[0] / 2 * math.sin(clamp)  # the first joint
    joints = shape.row_joints_mm[0]
    assert shape.heights_mm.max() > 50.0  # a high arch, far from the flat layout
    assert np.allclose(chain.x_mm[0], x0) and np.allclose(chain.y_mm[0], z0)
    assert np.abs(joints[:, 0] - chain.x_mm).max() < 0.1
    assert np.abs(joints[:, 2] - chain.y_mm).max() < 0.1
    assert np.abs(shape.positions_mm[0, :, 0] - chain.marker_x_mm).max() < 0.1  # the cell centres
    assert np.abs(shape.heights_mm[0] - chain.marker_y_mm).max() < 0.1
    assert np.all(np.abs(shape.positions_mm[0, :, 1]) < 1e-9)  # nothing pushes the strip sideways


def test_failure_to_converge_raises_a_clear_error(pinned_net):
    with pytest.raises(NetSolverError, match=r"did not converge in 2 iterations: largest force"):
        pinned_net.solve(_bump(), start_heights_mm=-np.ones((9, 11)), max_iterations=2)


@pytest.mark.parametrize("bad, match", [
    (lambda p: p * np.nan, "finite positive"), (lambda p: p[:, :3], r"\(9, 11\)"), (lambda p: -p, "positive")])
def test_bad_pitch_is_rejected(pinned_net, bad, match):
    with pytest.raises(ValueError, match=match):
        pinned_net.solve(bad(_bump()))


def test_bad_configuration_is_rejected():
    with pytest.raises(ValueError, match="x_min: 'glued'"):
        NetSolver(3, 3, {"x_min": "glued"}, 37.0)
    with pytest.raises(ValueError, match="every node is held"):
        NetSolver(1, 2, {"x_min": "pinned", "x_max": "pinned"}, 37.0)
    with pytest.raises(ValueError, match="NetParameters.gravity"):
        NetParameters(gravity=math.inf)


def test_surface_levels_agree_on_the_ball_bench():
    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    model = LatticeModel(scene)
    model.command({"row1_centre": math.radians(50)})
    coarse, tight = SurfaceModel(scene, "net_coarse"), SurfaceModel(scene, "net")
    z_coarse = coarse.centres_m(model.cell_angles_rad)[..., 2]
    z_tight = tight.centres_m(model.cell_angles_rad)[..., 2]
    assert np.abs(z_tight).max() > 1e-3  # the expanded cells raise or sink the skin by mm
    assert np.abs(z_coarse - z_tight).max() < 1e-4  # coarse is within 0.1 mm of the tight solve
    geometric = SurfaceModel(scene, "geometric").centres_m(model.cell_angles_rad)
    assert np.all(geometric[..., 2] == 0)
    with pytest.raises(ValueError, match="fidelity must be one of"):
        SurfaceModel(scene, "exact")


@pytest.mark.parametrize("parameters", [
    NetParameters(dead_band_rad=math.radians(80)),  # huge backlash: only the skin stiffness bends
    NetParameters(gravity=0.0),  # weightless
    NetParameters(gravity=1.0, dead_band_rad=0.0),  # very heavy
    NetParameters(stretch=1e7),  # nearly inextensible bars
], ids=["huge-backlash", "weightless", "heavy", "stiff-bars"])
def test_extreme_parameters_still_converge_to_finite_shapes(parameters):
    net = NetSolver(7, 9, PINNED, 37.0, parameters)
    shape = net.solve(_bump(7, 9), start_heights_mm=-np.ones((7, 9)), max_iterations=400)
    assert np.isfinite(shape.positions_mm).all() and shape.max_force <= 1e-8
    assert np.all(np.diff(shape.energies) <= 1e-12 * np.abs(np.array(shape.energies[:-1])))


def test_a_taut_weightless_net_stays_flat():
    net = NetSolver(5, 6, PINNED, 37.0, NetParameters(gravity=0.0))
    shape = net.solve(np.full((5, 6), 37.0))
    assert shape.iterations == 0 and np.all(shape.heights_mm == 0.0)


def test_surface_model_starts_cold_after_a_failed_solve():
    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    model = LatticeModel(scene)
    model.command({"row1_centre": math.radians(50)})
    surface = SurfaceModel(scene, "net")
    surface.centres_m(model.cell_angles_rad)
    assert surface.last is not None  # the next solve would start warm from here
    real_solve, seen = surface.net.solve, []

    def failing_once(*args, **kwargs):
        seen.append(kwargs["previous"])
        if len(seen) == 1:
            raise NetSolverError("did not converge in 200 iterations")
        return real_solve(*args, **kwargs)
    surface.net.solve = failing_once
    with pytest.raises(NetSolverError):
        surface.centres_m(model.cell_angles_rad)
    surface.centres_m(model.cell_angles_rad)
    assert seen[0] is not None and seen[1] is None  # warm, then cold after the failure


def test_a_strand_on_its_table_arches_up_and_stays_on_it():
    scene = load_scene(SCENES / "strand_12.yaml")
    assert scene.boundary.table and scene.pitch_law is None  # the calibrated pitch law
    model = LatticeModel(scene)
    z = SurfaceModel(scene, "net").centres_m(model.cell_angles_rad)[..., 2] * 1e3
    assert z.max() > 30.0  # the locks' extra length leaves the table upwards
    assert z.min() > -0.5  # the table holds (a stiff penalty: a fraction of a mm at most)


HARD_CASES = {
    "huge-backlash": NetParameters(dead_band_rad=math.radians(80)),  # only the skin stiffness bends
    "stiff": NetParameters(stretch=1e7),  # nearly inextensible bars: a badly conditioned Hessian
    "heavy": NetParameters(gravity=1.0, dead_band_rad=0.0),
    "stiff-heavy-on-a-table": NetParameters(stretch=1e7, gravity=1.0, floor_mm=-5.0, floor_stiffness=1e3),
}


def _public_energy(net, pitch):
    """The public ``energy()`` of a solver's vector of unknowns (cell centres, then joint offsets)."""
    n, joints = net.rows * net.cols, net._joint_base + np.arange(net._joint_count)
    return lambda U: net.energy(pitch, U[: 3 * n].reshape(net.rows, net.cols, 3), U[joints])


def _energy_bound(before: float) -> float:
    """What one step may add to the energy: float round-off only (1e-12 relative plus a few ulps)."""
    return before + 1e-12 * abs(before) + 4 * math.ulp(abs(before))


class SteppedSolve:
    """A solve with its line search instrumented: every call's state, energy and free-coordinate
    gradient, and what it accepted.  Energies are re-evaluated from scratch through the solver's
    energy function, never taken from its bookkeeping."""

    def __init__(self, net: NetSolver):
        self.net, self.calls, self.rest = net, [], None
        line_search = net._line_search

        def recorded(state, step, g, energy, rest, halvings=30):
            accepted = line_search(state, step, g, energy, rest, halvings)
            self.rest = rest
            self.calls.append((state.copy(), np.array(g), energy,
                               None if accepted is None else (accepted[0].copy(), accepted[1], accepted[2])))
            return accepted
        net._line_search = recorded

    def energy(self, state) -> float:
        return self.net._terms(state, self.rest, False)[0]

    def free_gradient(self, state) -> np.ndarray:
        return np.ravel(self.net._terms(state, self.rest, False)[1])[self.net._free_index]

    @property
    def accepted(self):
        return [(state, energy, result) for state, _, energy, result in self.calls if result is not None]


def _hard_solve(case: str, start: str):
    net = NetSolver(7, 9, PINNED, 37.0, HARD_CASES[case])
    kwargs = {"max_iterations": 400}
    if start == "cold-dimpled":
        kwargs["start_heights_mm"] = -np.ones((7, 9))
    elif start == "warm":  # from the equilibrium of a smaller bump: a streaming update
        kwargs["previous"] = net.solve(_bump(7, 9, grow_mm=1.0), start_heights_mm=-np.ones((7, 9)), max_iterations=400)
    stepped = SteppedSolve(net)
    shape = net.solve(_bump(7, 9, grow_mm=3.0), **kwargs)
    return net, stepped, shape


@pytest.mark.parametrize("start", ["cold-dimpled", "cold-flat", "warm"])
@pytest.mark.parametrize("case", list(HARD_CASES))
def test_no_accepted_step_raises_the_energy_beyond_round_off(case, start):
    """Every step the line search accepts, re-evaluated from scratch, keeps the energy within
    round-off of the energy before it; the steps chain without jumps."""
    net, stepped, shape = _hard_solve(case, start)
    accepted = stepped.accepted
    assert shape.max_force <= 1e-8 and len(accepted) == shape.iterations > 0
    for i, (state, given_energy, (after_state, after_energy, _)) in enumerate(accepted):
        before, after = stepped.energy(state), stepped.energy(after_state)
        # the solver's own bookkeeping is the real energy of the states it holds
        assert given_energy == pytest.approx(before, rel=1e-12, abs=1e-12)
        assert after_energy == pytest.approx(after, rel=1e-12, abs=1e-12)
        assert after <= _energy_bound(before), f"step {i}: energy {before!r} -> {after!r}"
        if i:
            assert np.array_equal(state, accepted[i - 1][2][0])  # each step starts where the last one ended
    last = stepped.energy(accepted[-1][2][0])
    assert shape.energy == pytest.approx(last, rel=1e-12, abs=1e-12) and last < stepped.energy(accepted[0][0])
    np.testing.assert_allclose(shape.energies, [stepped.energy(accepted[0][0])] + [a[2][1] for a in accepted],
                               rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("near", ["converged", "perturbed", "cold-start"])
@pytest.mark.parametrize("case", list(HARD_CASES))
def test_line_search_refuses_a_step_that_raises_the_energy_by_more_than_round_off(case, near):
    """A descent direction whose full step overshoots the minimum along it until the energy rises
    by 1e-11 of its size (ten times the round-off allowance): the line search must shorten it.

    At a converged equilibrium the forces are so small that the sufficient-decrease term is
    negligible: only the round-off allowance decides there, so a looser one would let the rise in.
    """
    net, stepped, shape = _hard_solve(case, "cold-dimpled")
    free = net._free_index
    if near == "cold-start":  # where the cold solve started
        state, gradient = stepped.calls[0][0], stepped.calls[0][1]
    else:  # the equilibrium the solve ended at
        state = stepped.accepted[-1][2][0].copy()
        if near == "perturbed":
            state.ravel()[free] += 1e-3 * np.random.default_rng(2).standard_normal(len(free))
        gradient = stepped.free_gradient(state)
    energy = stepped.energy(state)
    direction = -gradient

    def rise(t):
        trial = state.copy()
        trial.ravel()[free] += t * direction
        return stepped.energy(trial) - energy
    target = 1e-11 * abs(energy)
    short, long = 0.0, 1e-12
    while rise(long) <= target:  # double past the minimum along the line until the energy is up
        short, long = long, 2 * long
    for _ in range(200):  # then bisect onto the rising crossing
        middle = (short + long) / 2
        short, long = (middle, long) if rise(middle) <= target else (short, middle)
    assert target < rise(long) < 2 * target
    assert long * np.abs(direction).max() <= net._max_step_mm  # inside the trust region: the step as given
    accepted = net._line_search(state, long * direction, gradient, energy, stepped.rest)
    assert accepted is not None  # a shorter step along a descent direction does lower the energy
    after = stepped.energy(accepted[0])
    assert after == accepted[1] and after <= _energy_bound(energy)
    if near != "converged":  # at the equilibrium what is left to gain is round-off itself
        assert after < energy
    full = state.copy()
    full.ravel()[free] += long * direction
    assert not np.array_equal(accepted[0], full)  # the step was shortened


def test_pitch_response_matches_finite_differences_of_solves():
    """The implicit-function-theorem response of an equilibrium to pitch changes equals central
    differences of tight warm solves, on a net with every boundary kind, a held cell and a dead band."""
    net = NetSolver(6, 8, {"x_min": "clamped", "x_max": "pinned", "y_min": "free", "y_max": "suspended"}, 37.0,
                    NetParameters(dead_band_rad=math.radians(8), gravity=1e-3, floor_mm=-30.0,
                                  clamp_angles_rad={"x_min": 0.1}), held_cells=((2, 3),))
    pitch = np.full((6, 8), 37.0)
    pitch[2:4, 2:6] += 2.0
    shape = net.solve(pitch, start_heights_mm=-np.ones((6, 8)), held_heights_mm=[5.0], tolerance=1e-11)
    assert np.abs(shape.heights_mm).max() > 5.0  # buckled: far from the flat frame
    changes = np.zeros((2, 6, 8))
    changes[0, 3, 2:5] = 1.0  # three cells of a row opening, as a servo does
    changes[1] = np.random.default_rng(0).standard_normal((6, 8))
    response = net.pitch_response(shape, pitch, changes)
    assert response.shape == (2, 6, 8, 3)
    h = 1e-4
    for change, moved in zip(changes, response):
        up, down = (net.solve(pitch + sign * h * change, previous=shape, held_heights_mm=[5.0],
                              tolerance=1e-11).positions_mm for sign in (1, -1))
        finite = (up - down) / (2 * h)
        assert np.abs(finite).max() > 1.0  # the cells really move, by mm per mm of pitch
        assert np.abs(moved - finite).max() < 1e-5 * np.abs(finite).max()
        assert moved[2, 3, 2] == 0.0 and np.all(moved[:, -1] == 0.0)  # the held cell and the pinned side stay


def test_pitch_response_refuses_a_saddle():
    net = NetSolver(5, 9, PINNED, 37.0, NetParameters(gravity=0.0))
    pitch = np.full((5, 9), 37.0)
    pitch[2] += 2.0  # a compressed row, still flat: a saddle the net buckles away from
    flat = net.solve(pitch, tolerance=1e9)
    assert flat.iterations == 0
    with pytest.raises(NetSolverError, match="not positive definite"):
        net.pitch_response(flat, pitch, np.ones((1, 5, 9)))
    with pytest.raises(ValueError, match=r"\(k, 5, 9\)"):
        net.pitch_response(flat, pitch, np.ones((5, 9)))


def test_a_net_creeping_towards_a_saddle_goes_down_its_negative_curvature_to_a_minimum():
    """The ball bench with one column of servos open: from the cold start the convex steps crept
    towards a saddle (largest force 3e-7 after 1000 iterations); the solver now steps down the
    Hessian's most negative curvature and converges to a minimum (its Hessian positive definite)."""
    from rads_model.hold_sites import servo_groups, site_pose
    from rads_model.surface import pitch_mm

    scene = load_scene(SCENES / "lattice_11x15_ball.yaml")
    surface = SurfaceModel(scene, "net")
    model = LatticeModel(scene)
    pose = site_pose(scene, servo_groups(scene)["column 7 servos"])
    model.command({name: math.radians(deg) for name, deg in pose.items()})
    pitch = pitch_mm(scene, model.cell_angles_rad)
    shape = surface.net.solve(pitch, start_heights_mm=surface._cold_start_mm(), held_heights_mm=[], tolerance=1e-8)
    assert shape.iterations < 100
    surface.net.pitch_response(shape, pitch, np.ones((1,) + pitch.shape))  # raises at a saddle
