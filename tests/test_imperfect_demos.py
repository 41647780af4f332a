"""Learning from imperfect demonstrations with no ground truth (docs/algorithms.md §11).

Synthetic arrays (learners level), synthetic logs with a failed demonstration, and a
recorded simulator set in which the naive teacher failed once.
"""

import json
from pathlib import Path

import numpy as np
import pytest

import schemas as s
from kflog.app.cli import main
from kflog.constants import Topic
from kflog.errors import InputError
from kflog.execution import skill_reward
from kflog.log import LogReader, LogWriter
from kflog.skill import load_skill, skill_from_json
from kflog.skill.demos import read_demonstrations
from kflog.skill.learn import demo_diagnostics, learn_skill
from learners.dbn import KeyframeDBN
from learners.dbn._generate import ends_in, select_path
from learners.demo_flags import flag_demos, robust_z
from learners.progress import axis_states
from learners.reward import (
    final_states_from_ends,
    final_states_from_terminal,
    fit_pomrp_reward,
)

GOLDEN = Path(__file__).parent / "data" / "repair_558b771.json"


# ------------------------------------------------------------------ final states
def test_a_minority_end_state_is_not_final():
    # five demonstrations end in state 2, one (failed) in state 0 where all start
    end = np.zeros((6, 3))
    end[:5, 2] = 1.0
    end[5, 0] = 1.0
    assert final_states_from_ends(end).tolist() == [2]
    # the count rule of version-1 skill files makes the failed end state final too
    occupancy = np.array([[2.0, 1.0, 0.0], [1.0, 0.0, 5.0]])
    terminal = np.array([[0.5, 0.0, 0.0], [0.0, 0.0, 1.0]])  # ends: 1 in 0, 5 in 2
    assert final_states_from_terminal(occupancy, terminal).tolist() == [0, 2]
    assert final_states_from_terminal(occupancy, terminal, min_fraction=0.5).tolist() == [2]
    # the threshold is a parameter: one in six is enough at 1/6
    assert final_states_from_ends(end, min_fraction=1 / 6).tolist() == [0, 2]


def test_ties_spread_ends_and_the_start_state():
    tie = np.array([[1.0, 0.0], [1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    assert final_states_from_ends(tie).tolist() == [0, 1]
    # half the demonstrations ended where they started: that half is not the task
    assert final_states_from_ends(tie, start_states=np.array([0])).tolist() == [1]
    # no state reaches half: the one with most mass, but not the start state while
    # another state has end mass (state 0 holds 1.2 of 3, states 1 and 2 0.9 each)
    spread = np.array([[0.4, 0.3, 0.3], [0.2, 0.5, 0.3], [0.6, 0.1, 0.3]]) / 1.0
    assert final_states_from_ends(spread).tolist() == [0]
    assert final_states_from_ends(spread, start_states=np.array([0])).tolist() == [1]
    # naive open-box-2 s1305: two of six end where they started (0), the four that
    # moved the lid end in three states (1, 2, 3, 3); the start state must not win
    ends = np.eye(4)[[0, 0, 1, 2, 3, 3]]
    assert final_states_from_ends(ends, start_states=np.array([0])).tolist() == [3]
    # all but one end where they started: the start state is final (nothing else is)
    still = np.eye(3)[[0, 0, 0, 0, 0, 1]]
    assert final_states_from_ends(still, start_states=np.array([0])).tolist() == [0]
    with pytest.raises(ValueError, match="min_fraction"):
        final_states_from_ends(tie, min_fraction=0.0)


def test_reward_pays_only_for_the_given_final_states():
    chain_t = np.tile(np.eye(3), (1, 1, 1))
    kw = dict(transmat_goal=chain_t, occupancy=np.ones((1, 3)), goal_paths=None,
              means_goal=np.eye(3), covars_goal=np.tile(np.eye(3) * 0.01, (3, 1, 1)),
              startprob_goal=np.array([1.0, 0, 0]), terminal=np.full((1, 3), 0.5))
    assert fit_pomrp_reward(**kw, final_states=np.array([2])).values.tolist() == [0, 0, 1]
    with pytest.raises(ValueError, match="final_states"):
        fit_pomrp_reward(**kw, final_states=np.array([3]))


# ------------------------------------------------------------------ flagging
def test_flags_name_the_disagreeing_and_the_unlikely_demo():
    end = np.tile([0.0, 0.0, 1.0], (6, 1))
    end[3] = [0.9, 0.1, 0.0]
    ll = np.array([38.0, 37.5, 38.4, 37.9, 36.8, 20.0])
    flags = flag_demos(end, ll, np.array([2]))
    assert [(f.index, f.check) for f in flags] == [(3, "end_state"), (5, "likelihood")]
    assert flags[0].score == pytest.approx(0.0) and "goal state 0" in flags[0].reason
    assert flags[1].score == pytest.approx(robust_z(ll)[5]) and flags[1].score < -3.5
    # the MAD floor: near-identical fits do not make a 0.3-nat difference an outlier
    close = np.array([37.0, 37.01, 37.0, 37.02, 36.7])
    assert flag_demos(np.tile([0.0, 1.0], (5, 1)), close, np.array([1])) == []
    assert robust_z(close, mad_floor=1e-9)[4] < -3.5
    # with three demonstrations the likelihood check is off; the end check is not
    few = flag_demos(np.array([[0, 1.0], [0, 1.0], [1.0, 0]]), np.array([30.0, 30, -50]),
                     np.array([1]))
    assert [(f.index, f.check) for f in few] == [(2, "end_state")]


def _moving_demos(rng: np.random.Generator, n_good: int, n_failed: int):
    """(X, Y) pairs: good demos move y from 0 to 1 over 4 keyframes; failed ones stay."""
    base = np.array([[0.3, 0.0, 0.3], [0.1, 0.0, 0.25], [0.0, 0.0, 0.15], [0.0, 0.0, 0.3]])
    demos = []
    for i in range(n_good + n_failed):
        x = np.hstack([base + rng.normal(0, 0.004, base.shape), np.tile([1.0, 0, 0, 0], (4, 1))])
        prog = np.array([0.0, 0.0, 0.5, 1.0]) if i < n_good else np.zeros(4)
        y = np.stack([prog, 0.2 * prog], axis=1) + rng.normal(0, 0.01, (4, 2))
        demos.append((x, y))
    return demos


def test_fitted_model_flags_the_failed_array_demo():
    demos = _moving_demos(np.random.default_rng(3), n_good=5, n_failed=1)
    dbn = KeyframeDBN(n_goal_states=3, random_state=0).fit(demos)
    end, ll = demo_diagnostics(dbn, demos)
    start = np.array([int(np.argmax(sum(dbn.predict_proba(x, y).goal[0] for x, y in demos)))])
    final = final_states_from_ends(end, start_states=start)
    assert start[0] not in final
    assert [f.index for f in flag_demos(end, ll, final)] == [5]


# ------------------------------------------------------------------ trajectories
def test_the_chosen_path_ends_in_a_final_state():
    # joint states z = a * 2 + g; the most probable path stays in goal state 0
    paths = np.array([[0, 2, -1], [0, 3, -1], [0, 2, 5]])
    lengths = np.array([2, 2, 3])
    lp = np.array([-1.0, -2.0, -3.0])
    assert ends_in(paths, lengths, 2, np.array([1])).tolist() == [False, True, True]
    assert select_path(paths, lengths, lp, 2) == (0, True, True)
    assert select_path(paths, lengths, lp, 2, np.array([1])) == (1, True, True)
    # no valid path reaches F: the rule before §11, reported
    assert select_path(paths[:1], lengths[:1], lp[:1], 2, np.array([1])) == (0, True, False)


def test_generated_trajectory_and_axis_reach_the_final_state():
    demos = _moving_demos(np.random.default_rng(4), n_good=3, n_failed=3)
    dbn = KeyframeDBN(n_goal_states=2, random_state=0).fit(demos)
    end, _ = demo_diagnostics(dbn, demos)
    for g in range(2):
        traj = dbn.generate_trajectory(random_state=0, final_states=np.array([g]))
        assert traj.goal_states[-1] == g
    free = dbn.generate_trajectory(random_state=0)
    assert np.array_equal(free.goal_states, dbn.generate_trajectory(
        random_state=0, final_states=np.arange(2)).goal_states)
    assert axis_states(np.array([0, 0, 0]), np.array([1])) == (0, 1)
    assert axis_states(np.array([0, 0, 0]), None) == (0, 0)
    assert axis_states(np.array([0, 1, 2]), np.array([1, 2])) == (0, 2)
    assert axis_states(np.array([0, 0]), np.array([0])) == (0, 0)


# ------------------------------------------------------------------ logs and files
def _lid_cloud(angle: float, rng: np.random.Generator) -> np.ndarray:
    """A box body (0.2 x 0.2 x 0.1 m) with a 0.2 m lid hinged at the back, open by ``angle``."""
    body = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 0.1], (300, 3))
    u = rng.uniform(0, 0.2, 200)
    v = rng.uniform(-0.1, 0.1, 200)
    lid = np.stack([0.1 - u * np.cos(angle), v, 0.1 + u * np.sin(angle)], axis=1)
    return np.concatenate([body, lid]).astype(np.float32)


def write_demo(path: Path, seed: int, failed: bool = False) -> None:
    """A synthetic closing demonstration (5 keyframes); a failed one leaves the lid open."""
    rng = np.random.default_rng(seed)
    session = s.SessionInfo(task="close-box-1", object_name="box", teacher="naive",
                            software_version="test", seed=seed)
    base = np.array([[0.2, 0, 0.35], [0.05, 0, 0.3], [-0.02, 0, 0.22], [-0.05, 0, 0.13],
                     [0.0, 0, 0.3]])
    angles = np.full(5, np.pi / 2) if failed else np.linspace(np.pi / 2, 0.0, 5)
    with LogWriter(path, session=session) as w:
        for i, (p, a) in enumerate(zip(base, angles, strict=True)):
            t = (i + 1) * 1_000_000_000
            pos = p + rng.normal(0, 0.005, 3)
            w.write(Topic.KEYFRAME, s.Keyframe(index=i, pose=s.Pose(
                position=pos.tolist(), orientation=[1.0, 0, 0, 0]), label=f"k{i}"), t)
            w.write(Topic.KEYFRAME_CLOUD, s.PointCloud(points=_lid_cloud(a, rng),
                                                       frame_id="object"), t)


def _synthetic_set(tmp_path: Path) -> list[Path]:
    """Five closing demonstrations and one whose lid never moves (failed)."""
    paths = []
    for i in range(6):
        p = tmp_path / f"demo{i}.mcap"
        write_demo(p, seed=i, failed=(i == 2))
        paths.append(p)
    return paths


def test_learn_drops_the_failed_synthetic_demo(tmp_path):
    paths = _synthetic_set(tmp_path)
    demos = read_demonstrations(paths)
    skill, summary = learn_skill(demos, n_goal_states=3, random_state=0)
    assert [f.path for f in skill.flagged_demos] == [str(paths[2])]
    assert skill.flagged_demos[0].check == "end_state" and skill.flagged_demos[0].dropped
    assert [d.file for d in skill.demos] == [str(p) for i, p in enumerate(paths) if i != 2]
    assert summary.used == (True, True, False, True, True, True) and summary.n_demos == 6
    traj = skill.trajectory()
    assert traj.goal_states[-1] in skill.final_goal_states
    assert skill.progress_axis() is not None
    kept, ksum = learn_skill(demos, n_goal_states=3, random_state=0, keep_flagged=True)
    assert len(kept.demos) == 6 and not kept.flagged_demos[0].dropped
    assert ksum.flagged_index == (2,)


def test_good_demos_learn_the_same_skill_as_a_plain_fit(tmp_path):
    paths = [tmp_path / f"good{i}.mcap" for i in range(4)]
    for i, p in enumerate(paths):
        write_demo(p, seed=i)
    skill, summary = learn_skill(read_demonstrations(paths), n_goal_states=3, random_state=0)
    assert skill.flagged_demos == [] and all(summary.used)
    pairs = [(x, y) for x, y in zip([d.poses for d in read_demonstrations(paths)],
                                     summary.goal_features, strict=True)]
    plain = KeyframeDBN(n_goal_states=3, random_state=0).fit(pairs)
    for name in ("means_action_", "means_goal_", "terminal_", "transmat_goal_"):
        assert np.array_equal(getattr(plain, name), getattr(skill.dbn, name)), name
    assert np.array_equal(plain.generate_trajectory(random_state=0).goal_states,
                          skill.trajectory().goal_states)


def test_cli_json_learn_log_and_skill_file(tmp_path, capsys):
    paths = _synthetic_set(tmp_path)
    out = tmp_path / "skill.json"
    assert main(["learn", *map(str, paths), "--out", str(out), "--goal-states", "3",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [f["path"] for f in report["flagged_demos"]] == [str(paths[2])]
    assert report["flagged_demos"][0]["dropped"] and report["n_demos"] == 6
    assert report["n_used"] == 5 and report["skill"] == str(out)
    learn_log = Path(report["learn_log"])
    reader = LogReader(learn_log)
    assert str(paths[2]) in reader.session.notes and "end_state" in reader.session.notes
    sources = [m.message.source for m in reader.messages(Topic.DBN_ESTIMATE)]
    assert sources[2] == "demo 2: demo2.mcap [flagged end_state, dropped]"
    saved = load_skill(out)
    assert saved.flagged_demos[0].path == str(paths[2])
    assert saved.final_goal_states == tuple(report["final_goal_states"])
    # text mode names the file and the reason
    out2 = tmp_path / "kept.json"
    assert main(["learn", *map(str, paths), "--out", str(out2), "--goal-states", "3",
                 "--keep-flagged"]) == 0
    text = capsys.readouterr().out
    assert f"flagged demonstration {paths[2]} (end_state)" in text and "kept in the fit" in text
    assert len(load_skill(out2).demos) == 6


def test_version_1_skill_files_keep_their_reward_and_trajectory():
    g = json.loads(GOLDEN.read_text())
    skill = skill_from_json(g["skill"], source="golden")
    assert skill.final_goal_states is None and skill.flagged_demos == []
    dbn = skill.dbn
    old = final_states_from_terminal(dbn.goal_occupancy_, dbn.terminal_)
    assert old.tolist() == [1, 3]  # the count rule, kept for this file
    reward = skill_reward(skill, samples_per_keyframe=10.0)
    kw = dict(transmat_goal=dbn.transmat_goal_, occupancy=dbn.goal_occupancy_, goal_paths=None,
              means_goal=dbn.means_goal_, covars_goal=dbn.covars_goal_,
              startprob_goal=dbn.startprob_goal_, terminal=dbn.terminal_)
    assert np.array_equal(reward.values, fit_pomrp_reward(**kw, final_states=old).values)
    # the share rule would reward state 3 alone: a different reward
    assert not np.array_equal(reward.values,
                              fit_pomrp_reward(**kw, final_states=np.array([3])).values)
    assert np.array_equal(skill.trajectory().goal_states,
                          dbn.generate_trajectory(random_state=skill.generation_seed).goal_states)


# ------------------------------------------------------------------ recorded
@pytest.mark.slow
def test_recorded_naive_set_with_one_failed_demo(tmp_path, capsys):
    from kflog.record import record_demonstrations
    from kflog.sim.camera import CameraConfig

    results = record_demonstrations("close-box-2", "naive", 4, 11, tmp_path / "demos",
                                    camera=CameraConfig(width=64, height=48))
    failed = [str(r.path) for r in results if not r.task_success]
    assert len(failed) == 1  # seed 11: the naive teacher left the lid open once
    out = tmp_path / "skill.json"
    assert main(["learn", *[str(r.path) for r in results], "--out", str(out), "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert [f["path"] for f in report["flagged_demos"]] == failed
    skill = load_skill(out)
    assert len(skill.demos) == 3 and failed[0] not in [d.file for d in skill.demos]
    traj = skill.trajectory()
    assert traj.goal_states[-1] in skill.final_goal_states
    assert traj.goal_states[0] not in skill.final_goal_states
    assert skill.progress_axis() is not None


def test_bad_final_states_and_flags_in_a_skill_file_are_named(tmp_path):
    raw = json.loads(json.loads(GOLDEN.read_text())["skill"])
    raw.update(schema_version=2, final_goal_states=[9])
    with pytest.raises(InputError, match=r"final_goal_states .*\[9\]"):
        skill_from_json(json.dumps(raw), source="bad.json")
    raw.update(final_goal_states=[3], flagged_demos=[
        {"path": "d.mcap", "check": "looks odd", "score": 0.0, "dropped": True}])
    with pytest.raises(InputError, match=r"bad\.json: field flagged_demos\.0\.check.*looks odd"):
        skill_from_json(json.dumps(raw), source="bad.json")
    raw["flagged_demos"][0]["check"] = "end_state"
    skill = skill_from_json(json.dumps(raw), source="ok.json")
    assert skill.final_goal_states == (3,) and skill.flagged_demos[0].dropped
    assert skill.trajectory().goal_states[-1] == 3
