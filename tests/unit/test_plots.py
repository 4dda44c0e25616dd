"""Figures of a recorded run (telerehab_eval.plots) from small synthetic bags: no ROS graph."""
from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from matplotlib.image import imread

from telerehab_eval import plots
from telerehab_eval.bag import BagError, BagSink, make_typestore
from telerehab_eval.offline import score_bag
from telerehab_eval.plots import (LABELS, MAX_POINTS, REGION_E, REGION_F, _estimate_groups,
                                  decimate, load_run, make_figures, plot_bag)

TS = make_typestore()
T = TS.types
EPOCH_NS = 1_700_000_000_000_000_000
PERIOD_NS = 1_000_000
NAMES = ["elbow", "wrist"]
E_START = [0.8, 1.2]
JS, CS = "sensor_msgs/msg/JointState", "telerehab_msgs/msg/ControllerState"
JT, HDR = "telerehab_msgs/msg/JointTorque", "std_msgs/msg/Header"
SCORE = "telerehab_msgs/msg/Score"
BILATERAL = {"positions", "impedance_error", "torques", "telepresence", "estimates"}
SINGLE = {"positions", "impedance_error", "estimates"}


def _header(ns):
    sec, nsec = divmod(ns, 1_000_000_000)
    return T[HDR](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="")


def _a(values):
    return np.asarray(values, dtype=np.float64)


def _cdr(msg):
    return bytes(TS.serialize_cdr(msg, msg.__msgtype__))


def _state(ns, q):
    z = _a(np.zeros(len(q)))
    return T[JS](header=_header(ns), name=list(NAMES), position=_a(q), velocity=z, effort=z)


def _control(ns, q_d, q_imp, xi, tau_net, est_names, est, adapting, fault=""):
    z = _a(np.zeros(len(q_d)))
    return T[CS](header=_header(ns), controller="arii", name=list(NAMES), position_desired=_a(q_d),
                 velocity_desired=z, acceleration_desired=z, position_impedance=_a(q_imp),
                 velocity_impedance=z, impedance_error=_a(xi), impedance_error_rate=z,
                 sliding_error=z, tau_net=_a(tau_net), command_unsaturated=z, command=z,
                 adapting=adapting, saturated=False, fault=bool(fault), fault_reason=fault, rejected=False, rejected_reason="",
                 estimate_names=list(est_names), estimates=_a(est))


def _torque(ns, role, tau):
    return T[JT](header=_header(ns), role=role, name=list(NAMES), torque=_a(tau))


class Run:
    """Signals of a synthetic 2-joint run: q_d,imp holds still at the start of region E
    and moves away from it later (so region F starts after E)."""

    def __init__(self, n=2000, est_names=("a1", "a2", "a3")):
        t = np.arange(n) * PERIOD_NS * 1e-9
        self.n, self.t = n, t
        self.stamps = [EPOCH_NS + k * PERIOD_NS for k in range(n)]
        self.q_d = np.stack([0.6 * np.sin(2 * t), 0.4 * np.sin(3 * t)], axis=1)
        shift = np.stack([np.clip(t - 1.0, 0, None), np.clip(t - 1.5, 0, None)], axis=1)
        self.q_imp = 0.5 * self.q_d * (t[:, None] < 0.5) + 0.2 * shift
        self.q = self.q_imp + 0.002 * np.cos(50 * t)[:, None]
        self.q_s = np.roll(self.q, 100, axis=0)
        self.tau_p = np.stack([0.5 * np.sin(t), 0.2 * np.cos(t)], axis=1)
        self.tau_refl = -0.9 * self.tau_p * (t[:, None] >= np.asarray(E_START))
        self.tau_net = self.tau_p + self.tau_refl
        self.est_names = list(est_names)
        self.est = np.outer(t, np.arange(1, len(est_names) + 1))
        self.adapt_until = n // 2

    def write(self, path, bilateral=True, skip=(), params=None, start=True, odd=()):
        """The bag at ``path`` (topics in ``skip`` left out), params.yaml next to it.
        Samples in ``odd`` get a longer controller state (a fault text) and a tau_refl
        with one value only (unusable)."""
        with BagSink(path, TS) as sink:
            if start:
                sink.write("/telerehab/start", HDR, _cdr(_header(EPOCH_NS)), EPOCH_NS)
            for k, ns in enumerate(self.stamps):
                rec = [("/master/joint_states", JS, _state(ns, self.q[k])),
                       ("/master/controller_state", CS,
                        _control(ns, self.q_d[k], self.q_imp[k], self.q[k] - self.q_imp[k],
                                 self.tau_net[k], self.est_names, self.est[k],
                                 k < self.adapt_until, "position limit" if k in odd else ""))]
                if bilateral:
                    refl = self.tau_refl[k][:1] if k in odd else self.tau_refl[k]
                    rec += [("/master/human_torque", JT, _torque(ns, "patient", self.tau_p[k])),
                            ("/master/tau_refl", JT, _torque(ns, "reflected", refl)),
                            ("/slave/joint_states", JS, _state(ns, self.q_s[k]))]
                for topic, msgtype, msg in rec:
                    if topic not in skip:
                        sink.write(topic, msgtype, _cdr(msg), ns + 50_000)
            sink.write("/eval/score", SCORE, _cdr(T[SCORE](
                header=_header(self.stamps[-1]), scenario="exo-tele", controller="arii",
                strategy="htr" if bilateral else "none", mode="lockstep", seed=1,
                duration_s=self.n * 1e-3, final=True, rejected_samples=0, unscored_samples=0, joints=[], regions=[])), self.stamps[-1] + 10**6)
        if params is None:
            params = {"/**": {"joint_names": NAMES, "period": 0.001, "duration": self.n * 1e-3}}
            if bilateral:
                params["/**"]["bilateral_start"] = E_START
                params["evaluator"] = {"telepresence": True, "scenario": "exo-tele"}
        doc = {k: {"ros__parameters": v} for k, v in params.items()}
        (path.parent / "params.yaml").write_text(yaml.safe_dump(doc))
        return path


@pytest.fixture(scope="module")
def run():
    return Run()


@pytest.fixture(scope="module")
def bilateral_bag(tmp_path_factory, run):
    return run.write(tmp_path_factory.mktemp("tele") / "bag")


@pytest.fixture(scope="module")
def single_bag(tmp_path_factory, run):
    return run.write(tmp_path_factory.mktemp("single") / "bag", bilateral=False)


def _labels(ax):
    return [line.get_label() for line in ax.get_lines() if not line.get_label().startswith("_")]


def _spans(ax, label):
    """(x0, x1) of the shaded spans with ``label`` (data coordinates)."""
    return [(p.get_x(), p.get_x() + p.get_width()) for p in ax.patches if p.get_label() == label]


def test_bilateral_run_gives_five_valid_pngs_next_to_the_bag(bilateral_bag):
    files = plot_bag(bilateral_bag)
    assert {f.stem for f in files} == BILATERAL
    assert all(f.parent == bilateral_bag.parent / "plots" for f in files)
    for f in files:
        assert f.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        image = imread(f)
        assert image.ndim == 3 and image.shape[0] > 300 and image.shape[1] > 800


def test_single_run_has_no_torque_or_telepresence_figure(single_bag, tmp_path):
    files = plot_bag(single_bag, tmp_path / "out")
    assert [f.stem for f in files] == ["positions", "impedance_error", "estimates"]
    assert all(f.is_file() and f.parent == tmp_path / "out" for f in files)
    figs = make_figures(load_run(single_bag))
    assert set(figs) == SINGLE
    for ax in figs["positions"].axes:  # no regions without a bilateral run, no slave
        assert not ax.patches
        assert _labels(ax) == [LABELS["q_d"], LABELS["q_imp"], LABELS["q"]]


def test_line_labels_per_figure(bilateral_bag, run):
    figs = make_figures(load_run(bilateral_bag))
    assert set(figs) == BILATERAL
    expect = {"positions": ["q_d", "q_imp", "q_s", "q"], "impedance_error": ["xi"],
              "torques": ["tau_net", "tau_p", "tau_refl", "neg_tau_refl"], "telepresence": ["tp"]}
    for name, keys in expect.items():
        axes = figs[name].axes
        assert len(axes) == len(NAMES), name
        for ax, joint in zip(axes, NAMES):
            assert _labels(ax) == [LABELS[k] for k in keys], name
            assert joint in ax.get_ylabel()
            legend = [t.get_text() for t in ax.get_legend().get_texts()]
            assert legend[:2] == [REGION_E, REGION_F]
        assert axes[-1].get_xlabel() == "time [s]"
        assert "exo-tele" in figs[name].get_suptitle() and "ARII" in figs[name].get_suptitle()
    (est_ax,) = figs["estimates"].axes
    assert _labels(est_ax) == run.est_names + ["adaptation off"]
    off = [ln for ln in est_ax.get_lines() if ln.get_label() == "adaptation off"][0]
    assert off.get_xdata()[0] == pytest.approx(run.adapt_until * 1e-3)
    assert figs["telepresence"].axes[0].collections      # the filled gap to zero


def test_positions_are_drawn_in_degrees(bilateral_bag, run):
    ax = make_figures(load_run(bilateral_bag))["positions"].axes[1]
    lines = {ln.get_label(): ln for ln in ax.get_lines()}
    np.testing.assert_allclose(lines[LABELS["q"]].get_ydata(), np.degrees(run.q[:, 1]))
    np.testing.assert_allclose(lines[LABELS["q"]].get_xdata(), run.t, atol=1e-12)
    assert "deg" in ax.get_ylabel()
    ax = make_figures(load_run(bilateral_bag))["impedance_error"].axes[0]
    (xi,) = [ln for ln in ax.get_lines() if ln.get_label() == LABELS["xi"]]
    np.testing.assert_allclose(xi.get_ydata(), np.degrees(run.q[:, 0] - run.q_imp[:, 0]))


def test_region_shading_matches_bilateral_start_and_the_offline_score(bilateral_bag):
    data = load_run(bilateral_bag)
    scored = score_bag(bilateral_bag)["joints"]
    f_start = [j["region_f_start_s"] for j in scored]
    assert all(f is not None for f in f_start) and f_start[0] > E_START[0]
    np.testing.assert_array_equal(data.f_start, f_start)
    for name in ("positions", "impedance_error", "torques", "telepresence"):
        for j, ax in enumerate(make_figures(data)[name].axes):
            (e,) = _spans(ax, REGION_E)
            (f,) = _spans(ax, REGION_F)
            assert e == pytest.approx((E_START[j], data.t_end))
            assert f == pytest.approx((f_start[j], data.t_end))


def test_region_f_not_reached_leaves_only_region_e(tmp_path):
    run = Run(n=1000)   # q_d,imp starts to move at 1.0 s / 1.5 s: no F before 1 s
    bag = run.write(tmp_path / "bag")
    data = load_run(bag)
    assert np.isnan(data.f_start).all()
    ax = make_figures(data)["positions"].axes[0]
    assert _spans(ax, REGION_E) == [pytest.approx((E_START[0], data.t_end))]
    assert _spans(ax, REGION_F) == []


@pytest.mark.parametrize("skip, bilateral, topic", [
    ({"/master/controller_state"}, False, "/master/controller_state"),
    ({"/master/joint_states"}, True, "/master/joint_states"),
    ({"/master/human_torque"}, True, "/master/human_torque"),
])
def test_missing_topic_is_named(tmp_path, skip, bilateral, topic):
    bag = Run(n=50).write(tmp_path / "bag", bilateral=bilateral, skip=skip)
    with pytest.raises(BagError, match=topic) as err:
        plot_bag(bag)
    assert "\n" not in str(err.value)
    assert not (tmp_path / "plots").exists()


def test_telepresence_params_without_tau_refl_is_an_error(tmp_path):
    params = {"/**": {"joint_names": NAMES, "bilateral_start": E_START},
              "evaluator": {"telepresence": True}}
    bag = Run(n=50).write(tmp_path / "bag", bilateral=False, params=params)
    with pytest.raises(BagError, match="/master/tau_refl"):
        plot_bag(bag)


def test_bad_paths_and_params_are_bag_errors(tmp_path):
    with pytest.raises(BagError, match="no such bag"):
        plot_bag(tmp_path / "nothing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a rosbag2 bag"):
        plot_bag(tmp_path / "empty")
    params = {"/**": {"joint_names": NAMES, "bilateral_start": [1.0]}}
    bag = Run(n=50).write(tmp_path / "bag", params=params)
    with pytest.raises(BagError, match="bilateral_start"):
        plot_bag(bag)


def test_bare_bag_without_params_or_start(tmp_path):
    """No params.yaml and no /telerehab/start: names from the messages, t from the first
    sample, the title from the final score, no region shading."""
    run = Run(n=300)
    bag = run.write(tmp_path / "bag", start=False)
    (tmp_path / "params.yaml").unlink()
    data = load_run(bag)
    assert data.names == NAMES and data.state.t[0] == 0.0 and data.e_start is None
    figs = make_figures(data)
    assert set(figs) == BILATERAL
    assert "exo-tele" in figs["torques"].get_suptitle()
    assert not figs["positions"].axes[0].patches


def test_rbfnn_outputs_are_grouped_by_matrix(tmp_path):
    names = ["M11", "M12", "M21", "M22", "C11", "C12", "C21", "C22"]
    assert _estimate_groups(names) == [[0, 1, 2, 3], [4, 5, 6, 7]]
    assert _estimate_groups(["m", "c"]) == [[0], [1]]
    assert _estimate_groups(["a1", "a2", "a3"]) == [[0, 1, 2]]
    bag = Run(n=200, est_names=names).write(tmp_path / "bag", bilateral=False)
    axes = make_figures(load_run(bag))["estimates"].axes
    assert [_labels(ax)[:-1] for ax in axes] == [names[:4], names[4:]]


def test_decimate_keeps_extremes_and_bounds_the_points():
    rng = np.random.default_rng(1)
    x = np.arange(150_001) * 1e-3
    y = rng.normal(size=x.size)
    y[12_345], y[99_999], y[-1] = 50.0, -40.0, 60.0     # the last one in the short bucket
    xs, ys = decimate(x, y, MAX_POINTS)
    assert 0.9 * MAX_POINTS < len(xs) <= MAX_POINTS and np.all(np.diff(xs) > 0)
    assert ys.max() == 60.0 and ys.min() == -40.0 and 50.0 in ys
    np.testing.assert_array_equal(ys, y[np.searchsorted(x, xs)])   # samples, not averages
    short_x, short_y = decimate(x[:100], y[:100], MAX_POINTS)
    assert np.array_equal(short_x, x[:100]) and np.array_equal(short_y, y[:100])
    y[:1000] = np.nan                 # whole NaN buckets do not break it
    _, ys = decimate(x, y, MAX_POINTS)
    assert np.nanmax(ys) == 60.0 and math.isnan(ys[0])
