"""The closed-loop runner and the tracking error (4.18)."""
import numpy as np
import pytest

from softkoop.mpc.closed_loop import ClosedLoopResult, run_closed_loop, tracking_error
from softkoop.mpc import KMPC, ControllerBase, MPCWeights, SolveStatus
from softkoop.data.references import circle


class Integrator:
    """y+ = y + Ts u in the plane."""

    Ts, n_outputs, n_inputs = 0.1, 2, 2
    u_bounds = (np.full(2, -1.0), np.full(2, 1.0))

    def reset(self, y0=(0.0, 0.0)):
        self.y = np.asarray(y0, float).copy()
        return self.y.copy()

    def step(self, u):
        self.y = self.y + self.Ts * np.asarray(u)
        return self.y.copy()


def controller(horizon=5):
    return KMPC.from_matrices(np.eye(2), 0.1 * np.eye(2), np.eye(2), horizon,
                              MPCWeights(running=10.0, terminal=100.0, input=1e-3), u_bounds=(-1.0, 1.0))


def test_tracking_error_is_euclidean_distance():
    np.testing.assert_allclose(tracking_error([[3.0, 4.0], [0.0, 0.0]], [[0.0, 0.0], [0.0, 1.0]]), [5.0, 1.0])
    with pytest.raises(ValueError, match=r"reference: expected shape \(2, 2\)"):
        tracking_error(np.zeros((2, 2)), np.zeros((3, 2)))


def test_run_closed_loop_records_the_run():
    ref = circle(0.1, 6.0, radius=0.2, centre=(0.2, 0.0))
    plant = Integrator()
    out = run_closed_loop(plant, controller(), ref, progress=False, reset_kwargs={"y0": (0.4, 0.0)})
    T = len(ref)
    assert isinstance(out, ClosedLoopResult)
    assert out.trajectory.y.shape == (T, 2) and out.trajectory.u.shape == (T, 2)
    assert out.solve_times.shape == (T - 1,) and len(out.statuses) == T - 1
    assert out.status_counts() == {"OPTIMAL": T - 1}
    np.testing.assert_allclose(out.errors, np.linalg.norm(out.trajectory.y - ref.y, axis=1))
    # the plant's outputs are the responses to the recorded inputs
    np.testing.assert_allclose(out.trajectory.y[1:], out.trajectory.y[:-1] + 0.1 * out.trajectory.u[:-1])
    assert np.all(np.abs(out.trajectory.u) <= 1.0 + 1e-9)
    assert out.mean_error < 0.02 and out.mean_solve_time > 0
    assert out.controller == "KMPC"


def test_run_closed_loop_arguments():
    with pytest.raises(ValueError, match="reference: expected at least 2 rows"):
        run_closed_loop(Integrator(), controller(), np.zeros((1, 2)), progress=False)
    out = run_closed_loop(Integrator(), controller(), np.ones((50, 2)), n_steps=10, progress=False,
                          output_selection=np.eye(2))
    assert out.trajectory.y.shape == (11, 2) and out.errors[0] == pytest.approx(np.sqrt(2))
    assert all(s is SolveStatus.OPTIMAL for s in out.statuses)


class NoBounds:
    """A plant missing part of the Plant contract."""

    Ts, n_outputs = 0.1, 2

    def __init__(self):
        self.resets = 0

    def reset(self):
        self.resets += 1
        return np.zeros(2)

    def step(self, u):
        return np.zeros(2)


def test_plant_missing_members_is_refused_before_reset():
    plant = NoBounds()
    with pytest.raises(TypeError, match="plant: expected a softkoop.systems.Plant.*lacks n_inputs, u_bounds"):
        run_closed_loop(plant, controller(), np.zeros((5, 2)), progress=False)
    assert plant.resets == 0


def test_controller_missing_members_is_refused_before_reset():
    class Half:
        horizon = 3

        def step(self, y, r):
            raise AssertionError("never called")

    plant = Integrator()
    with pytest.raises(TypeError, match="controller: expected a softkoop.mpc.Controller.*lacks n_inputs, "
                                        "n_ref, output_selection, Ts, observe_applied, reset"):
        run_closed_loop(plant, Half(), np.zeros((5, 2)), progress=False)


def test_controller_input_count_must_match_the_plant():
    ctl = KMPC.from_matrices(np.eye(2), 0.1 * np.ones((2, 1)), np.eye(2), 3, MPCWeights(input=1e-3))
    with pytest.raises(ValueError, match="controller: expected n_inputs equal to the plant's n_inputs=2, "
                                         "received n_inputs=1"):
        run_closed_loop(Integrator(), ctl, np.zeros((5, 2)), progress=False)


def test_the_loop_reports_the_applied_input_to_the_controller():
    ctl = controller()
    seen = []
    original = ctl.observe_applied
    ctl.observe_applied = lambda u: (seen.append(np.array(u)), original(u))
    out = run_closed_loop(Integrator(), ctl, np.ones((8, 2)), progress=False)
    assert len(seen) == 7
    np.testing.assert_array_equal(np.array(seen), out.trajectory.u[:-1])


def test_a_non_finite_controller_input_is_refused():
    class Bad(ControllerBase):
        horizon, n_inputs = 2, 2

        def step(self, y, r):
            from softkoop.mpc import MPCResult
            return MPCResult(np.array([np.nan, 0.0]), np.zeros((2, 2)), np.zeros((3, 2)), 0.0,
                             SolveStatus.OPTIMAL, 0.0)

        def observe_applied(self, u):
            pass

        def reset(self, u_init=None):
            pass

    with pytest.raises(ValueError, match=r"controller: step 0: result.u: expected 2 finite real values, received 1 NaN or infinite entries"):
        run_closed_loop(Integrator(), Bad(), np.zeros((5, 2)), progress=False)


@pytest.mark.parametrize("u, why", [
    (np.array([1.0 + 1j, 0.0]), "ndarray of dtype complex128"),
    (np.array([True, False]), "ndarray of dtype bool"),
    (None, "None"),
    (np.zeros(3), r"shape \(3,\)"),
    ([np.inf, 0.0], "1 NaN or infinite entries"),
])
def test_one_command_check_in_both_loops(u, why):
    """run_closed_loop raises and the hardware loop records the same reason (softkoop.mpc.protocol.check_command)."""
    from softkoop.hardware import FakeClock, LoopSettings, SimRig
    from softkoop.hardware._plan import check_result
    from softkoop.hardware.loop import ControlLoop
    from softkoop.mpc.protocol import check_command
    from softkoop.systems import FirstOrderLag
    from types import SimpleNamespace

    assert check_command(u, 2)[0] is None
    assert check_command([1, 2], 2)[0].dtype == np.float64 and check_command([1, 2], 2)[1] is None

    class Answers(ControllerBase):
        horizon, n_inputs = 2, 2

        def step(self, y, r):
            return SimpleNamespace(u=u, status=SolveStatus.OPTIMAL, solve_time=0.0)

        def observe_applied(self, v):
            pass

        def reset(self, u_init=None):
            pass

    expected = rf"result.u: expected 2 finite real values, received {why}"
    with pytest.raises(ValueError, match=rf"controller: step 0: {expected}"):
        run_closed_loop(Integrator(), Answers(), np.zeros((5, 2)), progress=False)
    assert check_result(Answers().step(None, None), 2)[3] is not None
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    loop = ControlLoop(20.0, rig.output, rig.source, Answers(), clock=clock, reference=np.zeros((5, 2)),
                       settings=LoopSettings(watchdog_thread=False, threaded_controller=False))
    with loop:
        rep = loop.run(n_ticks=2)
    assert rep.faults["CMD_INVALID"] == 2
    import re
    assert re.search(rf"last invalid answer: {expected}", rep.message)


def test_one_reference_window_for_the_mpc_the_hardware_loop_and_playback():
    from softkoop.data.tracking import window
    from softkoop.hardware import FakeClock, LoopSettings, Playback, SimRig
    from softkoop.hardware.loop import ControlLoop
    from softkoop.systems import FirstOrderLag

    ref = np.arange(10.0).reshape(5, 2)
    np.testing.assert_array_equal(window(ref, 3, 3), ref[[4, 4, 4]])
    np.testing.assert_array_equal(window(ref, 3, 3, lead=0), ref[[3, 4, 4]])
    play = Playback(ref, horizon=3)
    np.testing.assert_array_equal(play.window(3), window(ref, 3, 3, lead=0))
    with pytest.raises(ValueError, match="lead: expected an integer >= 0"):
        window(ref, 0, 2, lead=-1)
    clock = FakeClock()
    rig = SimRig(FirstOrderLag(), clock)
    loop = ControlLoop(20.0, rig.output, rig.source, play, clock=clock, reference=ref,
                       settings=LoopSettings(watchdog_thread=False, threaded_controller=False, horizon=3))
    np.testing.assert_array_equal(loop._window(2), window(ref, 2, 3))


def test_one_tracking_error_for_runs_and_metrics():
    from softkoop.analysis.metrics import mean_euclidean_error

    y, r = np.array([[3.0, 4.0], [0.0, 0.0]]), np.array([[0.0, 0.0], [0.0, 1.0]])
    assert mean_euclidean_error(y, r) == pytest.approx(np.mean(tracking_error(y, r))) == pytest.approx(3.0)
    assert mean_euclidean_error(y, [[np.inf, 0.0], [0.0, 0.0]]) == np.inf      # a diverged prediction
    with pytest.raises(ValueError, match="reference: expected finite values"):
        tracking_error(y, [[np.inf, 0.0], [0.0, 0.0]])
