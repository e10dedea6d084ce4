"""The Rerun views, without a display: recordings (.rrd) read back with Rerun's own reader
(``rerun.chunk.RrdReader``) and compared with the session and profile values.

Ellipsoids are compared as matrices ``R diag(a²) Rᵀ`` (the eigenvector signs a frame may
take do not change the ellipsoid); Rerun stores float32, so tolerances are float32's.
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_line_error, write_csv
from scipy.spatial.transform import Rotation

from wiggle.compute import compute_profile
from wiggle.files.profile import read_profile
from wiggle.files.session import read_session, trials_from_events
from wiggle.study.references import load_reference_set

rerun = pytest.importorskip("rerun")

WIGGLE = str(Path(sys.executable).parent / "wiggle")
GREEN, YELLOW, RED = np.array([0, 210, 0]), np.array([230, 210, 0]), np.array([230, 0, 0])


def read_rrd(path: Path) -> dict[str, list[tuple[float | None, dict]]]:
    """{entity: [(t s or None for static, {column: value})]} from a recording."""
    from rerun.chunk import RrdReader

    rows: dict[str, list] = defaultdict(list)
    for chunk in RrdReader(str(path)).stream():
        rb = chunk.to_record_batch()
        import pyarrow as pa

        cols = {n: rb.column(n).to_pylist() for n in rb.schema.names if n not in ("t", "log_time")}
        t = rb.column("t").cast(pa.int64()).to_pylist() if "t" in rb.schema.names else None
        for k in range(rb.num_rows):
            when = None if t is None else t[k] * 1e-9
            rows[chunk.entity_path].append((when, {n: v[k] for n, v in cols.items()}))
    for v in rows.values():
        v.sort(key=lambda r: -1.0 if r[0] is None else r[0])
    return rows


def ellipsoid(axes, quaternion) -> np.ndarray:
    r = Rotation.from_quat(np.asarray(quaternion, dtype=float)).as_matrix()
    return r @ np.diag(np.asarray(axes, dtype=float) ** 2) @ r.T


def rgb(packed: int) -> np.ndarray:
    return np.array([(packed >> 24) & 255, (packed >> 16) & 255, (packed >> 8) & 255])


def expected_color(distance: float, reach: float) -> np.ndarray:
    """Green, yellow halfway, red at the reach: two straight blends."""
    u = min(distance / reach, 1.0)
    if u <= 0.5:
        return np.rint(GREEN + 2 * u * (YELLOW - GREEN))
    return np.rint(YELLOW + (2 * u - 1) * (RED - YELLOW))


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A fast simulated study recorded with the viewer writing an .rrd."""
    d = tmp_path_factory.mktemp("viewer")
    t = np.array([0.0, 30.0])
    write_csv(d / "traj.csv", "t,x,y,z", np.column_stack([t, [0.4, 0.6], [0.0, 0.1], [0.3, 0.3]]))
    res = subprocess.run(
        [
            WIGGLE,
            "record",
            "-o",
            d / "s.h5",
            "--fast",
            "--references",
            "icar2021",
            "--params",
            "study-icar2021",
            "--seed",
            "3",
            "--duration",
            "25",
            "--trajectory",
            d / "traj.csv",
            "--viewer",
            d / "live.rrd",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    compute_profile(d / "s.h5", d / "p.h5")
    return d


def test_live_recording_entities(recorded):
    rows = read_rrd(recorded / "live.rrd")
    for entity in (
        "/world/commanded",
        "/world/reference",
        "/world/marker",
        "/world/ee",
        "/world/perturbation",
        "/world/force",
        "/world/trajectory",
        "/world/trajectory/ahead",
        "/plots/principal/k1",
        "/plots/diagonal/kzz",
        "/plots/force",
        "/plots/accuracy/size",
        "/events",
        "/status",
    ):
        assert entity in rows, (entity, sorted(rows))
    assert not [p for p in recorded.iterdir() if p.name.endswith(".part")]


def test_live_ellipsoids_equal_the_computed_profile(recorded):
    prof = read_profile(recorded / "p.h5")
    rows = read_rrd(recorded / "live.rrd")["/world/commanded"]
    assert 25 * 20 <= len(rows) <= 25 * 35  # 3D at most ~30 Hz of loop time, not 100
    for when, row in rows[:: len(rows) // 12]:
        i = int(np.argmin(np.abs(prof.t - when)))
        assert abs(prof.t[i] - when) < 1e-8
        (axes,), (q,), (center,) = (
            row["Ellipsoids3D:half_sizes"],
            row["Ellipsoids3D:quaternions"],
            row["Ellipsoids3D:centers"],
        )
        np.testing.assert_allclose(axes, prof.axes[i], rtol=1e-6)
        np.testing.assert_allclose(
            ellipsoid(axes, q), ellipsoid(prof.axes[i], prof.rotation[i]), atol=1e-6
        )
        np.testing.assert_allclose(center, prof.position[i], atol=1e-6)
    k1 = [r for r in read_rrd(recorded / "live.rrd")["/plots/principal/k1"] if r[0] is not None]
    assert len(k1) == len(prof.t)  # the time series at the loop rate


def test_a_replay_shows_what_the_live_screen_showed(recorded, tmp_path):
    """``wiggle view`` of the session draws, entity by entity, at the same times, what the
    live view drew while it was recorded: the ellipsoid, marker, force, reference, the
    press ellipsoids and their hold, the status and the trial log (the replay adds one line:
    the trial the recording ended in). Only the cue sizes differ: the live view is fitted to
    the whole trajectory (30 s here), a replay to the part that was recorded (25 s)."""
    replay = tmp_path / "r.rrd"
    res = subprocess.run(
        [WIGGLE, "view", recorded / "s.h5", "-o", replay], capture_output=True, text=True
    )
    assert res.returncode == 0, res.stderr
    live, again = read_rrd(recorded / "live.rrd"), read_rrd(replay)
    for entity in (
        "/world/commanded",
        "/world/marker",
        "/world/force",
        "/world/reference",
        "/world/press/commanded",
        "/world/press/reference",
        "/world/press",
        "/status",
        "/plots/accuracy/size",
        "/plots/force",
    ):
        a, b = live[entity], again[entity]
        assert [w for w, _ in a] == pytest.approx([w for w, _ in b], abs=1e-9), entity
        for (_, ra), (_, rb) in zip(a, b, strict=True):
            for column in set(ra) - {"rerun.controls.RowId"}:
                x, y = ra[column], rb[column]
                if "radii" in column:
                    continue  # cue sizes: live fits the whole trajectory, a replay what was recorded
                if column == "Arrows3D:vectors":  # the same force, drawn to each one's scale
                    x, y = (np.array(v) / max(np.linalg.norm(v), 1e-300) for v in (x, y))
                if column == "Ellipsoids3D:quaternions":  # a frame's signs may differ
                    half = "Ellipsoids3D:half_sizes"
                    x, y = ellipsoid(ra[half][0], x[0]), ellipsoid(rb[half][0], y[0])
                if isinstance(x, np.ndarray) or (
                    isinstance(x, list) and x and isinstance(x[0], (float, list))
                ):
                    np.testing.assert_allclose(np.array(x, dtype=float), y, atol=2e-5)
                else:
                    assert x == y, (entity, column)
    log = lambda rows: [" ".join(r["TextLog:text"]) for _, r in rows["/events"]]  # noqa: E731
    assert log(again)[:-1] == log(live) and "unfinished" in log(again)[-1]
    assert sum("done: size" in line for line in log(live)) >= 2


def test_marker_colour_near_and_far(recorded):
    rows = read_rrd(recorded / "live.rrd")
    ee = {w: r["Points3D:positions"][0] for w, r in rows["/world/ee"]}
    reach = np.sqrt(2) * 0.5  # study-icar2021: sigma_max 0.5 m
    dist = []
    for when, row in rows["/world/marker"]:
        d = float(np.linalg.norm(np.subtract(row["Points3D:positions"][0], ee[when])))
        dist.append((d, rgb(row["Points3D:colors"][0])))
    dist.sort(key=lambda x: x[0])
    for d, colour in (dist[0], dist[-1]):
        np.testing.assert_allclose(colour, expected_color(d, reach), atol=1)
    assert dist[0][1][1] > dist[-1][1][1] and dist[0][1][0] < dist[-1][1][0]  # greener near


def test_marker_colour_rule():
    from wiggle.viewer.scene import marker_color

    assert marker_color(0.0, 0.5) == (0, 210, 0)
    assert marker_color(0.5, 0.5) == (230, 0, 0) == marker_color(2.0, 0.5)
    assert marker_color(0.25, 0.5) == (230, 210, 0)  # yellow halfway
    assert marker_color(0.125, 0.5) == (115, 210, 0)
    assert marker_color(0.375, 0.5) == (230, 105, 0)


def test_live_reference_of_each_trial(recorded):
    s = read_session(recorded / "s.h5")
    refs = {r.id: r for r in load_reference_set("icar2021").references}
    trials = trials_from_events(s.events)
    assert len(trials) >= 2
    rows = read_rrd(recorded / "live.rrd")["/world/reference"]
    for tr in trials:
        inside = [r for w, r in rows if tr.t_start + 0.05 < w < tr.t_end - 0.05]
        assert inside, tr
        ref = refs[tr.reference]
        for row in inside[:3]:
            (axes,), (q,) = row["Ellipsoids3D:half_sizes"], row["Ellipsoids3D:quaternions"]
            np.testing.assert_allclose(
                ellipsoid(axes, q),
                ellipsoid(ref.axes, Rotation.from_matrix(ref.frame).as_quat()),
                atol=1e-6,
            )


def test_view_a_profile(recorded, tmp_path):
    out = tmp_path / "p.rrd"
    res = subprocess.run(
        [WIGGLE, "view", recorded / "p.h5", "-o", out, "--every", "2"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    prof = read_profile(recorded / "p.h5")
    rows = read_rrd(out)
    commanded = rows["/world/commanded"]
    for when, row in commanded[:: max(1, len(commanded) // 10)]:
        i = int(np.argmin(np.abs(prof.t - when)))
        (axes,), (q,) = row["Ellipsoids3D:half_sizes"], row["Ellipsoids3D:quaternions"]
        np.testing.assert_allclose(axes, prof.axes[i], rtol=1e-6)
        np.testing.assert_allclose(q, prof.rotation[i], atol=1e-6)  # the stored quaternion itself
    (trail,) = [r for _, r in rows["/world/trail"]]
    n_trail = len(np.unique(np.searchsorted(prof.t, np.arange(prof.t[0], prof.t[-1] + 1e-9, 2.0))))
    assert len(trail["Ellipsoids3D:half_sizes"]) == n_trail
    # each trial: the ellipsoid at the press over its reference, with its scores
    refs = {r.id: r for r in load_reference_set("icar2021").references}
    press = rows["/world/press/reference"]
    assert len(press) == len(prof.trials)
    for (when, row), tr in zip(press, prof.trials, strict=True):
        assert when == pytest.approx(tr.t_end)
        np.testing.assert_allclose(
            row["Ellipsoids3D:half_sizes"][0], refs[tr.reference].axes, rtol=1e-6
        )
    commanded_at_press = rows["/world/press/commanded"]
    for (_, row), tr in zip(commanded_at_press, prof.trials, strict=True):
        i = int(np.searchsorted(prof.t, tr.t_end, side="right") - 1)
        np.testing.assert_allclose(row["Ellipsoids3D:half_sizes"][0], prof.axes[i], rtol=1e-6)
    texts = [" ".join(r["TextLog:text"]) for _, r in rows["/events"]]
    assert sum(" done: size " in x for x in texts) == len(prof.trials)
    # no reference outlives its trial: at each press the next trial's reference replaces it
    # (the demo starts the next trial at the press), or it is cleared after the last; the
    # press ellipsoids stay PRESS_HOLD_S = 2 s, whenever the next trial starts
    changed = {round(w, 9) for w, _ in rows["/world/reference"] if w is not None}
    for tr in prof.trials:
        assert round(tr.t_end, 9) in changed
    press_cleared = [w for w, r in rows["/world/press"] if "Clear:is_recursive" in r]
    ends = [tr.t_end + 2.0 for tr in prof.trials if tr.t_end + 2.0 <= prof.t[-1]]
    np.testing.assert_allclose(press_cleared, ends, atol=1e-9)
    # the accuracy plot and the status are filled: the live accuracies inside each trial
    size = [(w, r) for w, r in rows["/plots/accuracy/size"] if w is not None]
    assert size and all(
        any(tr.t_start - 1e-9 <= w <= tr.t_end + 1e-9 for tr in prof.trials) for w, _ in size
    )
    assert len(rows["/status"]) >= 2 * len(prof.trials)


def test_view_a_session_and_several_files(recorded, tmp_path):
    out = tmp_path / "s.rrd"
    res = subprocess.run(
        [WIGGLE, "view", recorded / "s.h5", recorded / "p.h5", "-o", out],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert res.returncode == 0, res.stderr
    rows = read_rrd(out)
    assert (
        "/world/s/marker" in rows and "/world/p/commanded" in rows and "/world/p/marker" not in rows
    )
    # each file's series where the panels look (plots/<panel>/...), not beside them
    for root in ("s", "p"):
        assert f"/plots/principal/{root}/k1" in rows and f"/plots/diagonal/{root}/kxx" in rows
        assert f"/events/{root}" in rows
    assert "/plots/force/s" in rows and not any(k.startswith("/plots/s") for k in rows)
    again = subprocess.run(
        [WIGGLE, "view", recorded / "s.h5", "-o", out], capture_output=True, text=True
    )
    assert_one_line_error(again, str(out), "already exists")


def test_without_rerun_one_error_line(recorded, tmp_path):
    blocker = tmp_path / "block"
    (blocker / "rerun").mkdir(parents=True)
    (blocker / "rerun" / "__init__.py").write_text("raise ImportError('blocked for the test')\n")
    env = dict(os.environ, PYTHONPATH=str(blocker))
    for args in (
        ["view", recorded / "p.h5", "-o", tmp_path / "x.rrd"],
        [
            "record",
            "-o",
            tmp_path / "s.h5",
            "--fast",
            "--duration",
            "1",
            "--viewer",
            tmp_path / "x.rrd",
        ],
    ):
        res = subprocess.run(
            [WIGGLE, *map(str, args)], capture_output=True, text=True, env=env, timeout=120
        )
        assert_one_line_error(res, 'pip install "wiggle[viewer]"')
    assert not (tmp_path / "x.rrd").exists() and not (tmp_path / "s.h5").exists()


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs the sim extra"
)
def test_view_with_the_robot_draws_the_arm_on_the_pose(tmp_path):
    """``view --robot panda --at``: the arm's capsules at each 3D frame are those MuJoCo's
    forward kinematics puts there for joints whose tool point is the (moved) end-effector."""
    from wiggle.robot.model import load_arm
    from wiggle.viewer.replay import view_files

    t = np.arange(0, 3.0, 0.01)
    position = np.column_stack([0.05 * np.sin(t), 0.1 * t, 0.0 * t])  # recorded at the origin
    prof = tmp_path / "p.h5"
    write_profile_file(prof, t, position)
    out = tmp_path / "arm.rrd"
    view_files([prof], out, robot="panda", at_m=(0.5, 0.0, 0.35))
    rows = read_rrd(out)
    links = [r for r in rows["/world/robot/links"] if r[0] is not None]
    ees = {round(r[0], 6): r[1] for r in rows["/world/ee"] if r[0] is not None}
    # at most 30 Hz over 3 s: every 4th row of 100 Hz (25 Hz), the last too
    assert 70 <= len(links) <= 91
    arm = load_arm("panda")
    tool_offset = arm.model.site_pos[arm.site][2]
    for when, cols in links[:: max(1, len(links) // 5)]:
        ee = np.array(ees[round(when, 6)]["Points3D:positions"][0])
        np.testing.assert_allclose(
            ee, position[round(when * 100)] + np.array([0.5, 0.0, 0.35]), atol=1e-6
        )
        starts = np.array(cols["Capsules3D:translations"])
        lengths = np.array(cols["Capsules3D:lengths"])
        quats = np.array(cols["Capsules3D:quaternions"])
        # Link 7's capsule (the last) stands vertically above the tool, flange down: its
        # lower end 0.03 m above link 7's origin... i.e. within 3 cm above the flange, which is
        # the tool point plus the hand's offset straight up.
        axis = Rotation.from_quat(quats[-1]).as_matrix()[:, 2]
        assert abs(abs(axis[2]) - 1.0) < 1e-6
        ends = np.array([starts[-1], starts[-1] + lengths[-1] * axis])
        lower = ends[np.argmin(ends[:, 2])]
        flange = ee + np.array([0.0, 0.0, tool_offset])
        np.testing.assert_allclose(lower[:2], ee[:2], atol=1e-4)
        assert 0.0 < lower[2] - flange[2] < 0.03
    assert len(np.array(links[0][1]["Capsules3D:radii"])) == int(
        (arm.model.geom_group == 1).sum() - (arm.model.geom_type == 6).sum()
    )


def write_profile_file(path, t, position, quaternion=(0.0, 0.0, 0.0, 1.0)):
    from wiggle.files.profile import ProfileInfo, ProfileWriter
    from wiggle.params import Params

    n = len(t)
    params = Params()
    info = ProfileInfo(
        "crafted.csv", "0" * 64, 100.0, params.method.window_samples(), params.to_dict()
    )
    w = ProfileWriter(path, info)
    k = np.tile(np.diag([200.0, 500.0, 900.0]), (n, 1, 1))
    w.append(
        t=t,
        position=position,
        stiffness=k,
        axes=np.tile([0.3, 0.2, 0.1], (n, 1)),
        rotation=np.tile(quaternion, (n, 1)),
        valid=np.ones(n, dtype=bool),
        haptic_stiffness=k / 100.0,
    )
    w.finish([], None)


@pytest.mark.skipif(
    __import__("importlib").util.find_spec("mujoco") is None, reason="needs the sim extra"
)
def test_record_viewer_with_the_robot(tmp_path):
    """``record --viewer FILE.rrd --robot panda``: the arm follows the end-effector along the
    trajectory, its tool on the pose (link 7 straight above it, flange down)."""
    t = np.array([0.0, 3.0])
    write_csv(
        tmp_path / "traj.csv", "t,x,y,z", np.column_stack([t, [0.5, 0.5], [-0.1, 0.1], [0.4, 0.4]])
    )
    res = subprocess.run(
        [
            WIGGLE,
            "record",
            "-o",
            tmp_path / "s.h5",
            "--duration",
            "2",
            "--fast",
            "--trajectory",
            tmp_path / "traj.csv",
            "--viewer",
            tmp_path / "live.rrd",
            "--robot",
            "panda",
        ],
        capture_output=True,
        text=True,
        timeout=180,
    )
    assert res.returncode == 0, res.stderr
    rows = read_rrd(tmp_path / "live.rrd")
    links = [r for r in rows["/world/robot/links"] if r[0] is not None]
    ees = {
        round(r[0], 6): np.array(r[1]["Points3D:positions"][0])
        for r in rows["/world/ee"]
        if r[0] is not None
    }
    assert len(links) >= 30
    # a free demonstration: the accuracy view says why it has nothing to show
    (note,) = [r for _, r in rows["/notes/accuracy"]]
    assert "free demonstration" in " ".join(note["TextDocument:text"])
    for when, cols in links[:: max(1, len(links) // 4)]:
        ee = ees[round(when, 6)]
        starts, lengths = (
            np.array(cols["Capsules3D:translations"]),
            np.array(cols["Capsules3D:lengths"]),
        )
        axis = Rotation.from_quat(np.array(cols["Capsules3D:quaternions"])[-1]).as_matrix()[:, 2]
        ends = np.array([starts[-1], starts[-1] + lengths[-1] * axis])
        lower = ends[np.argmin(ends[:, 2])]
        np.testing.assert_allclose(lower[:2], ee[:2], atol=1e-3)
    res = subprocess.run(
        [
            WIGGLE,
            "record",
            "-o",
            tmp_path / "t.h5",
            "--duration",
            "1",
            "--fast",
            "--robot",
            "panda",
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2 and "give --viewer too" in res.stderr
