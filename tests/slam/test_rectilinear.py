"""The rectilinear heading prior: drift recovered in a rectilinear room, exact odometry and a
world without right angles left alone, the real-log excerpts not made worse, the command line's
``--rectilinear`` and the wrapper's ``rectilinear``, bad settings refused."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from amigo_env.behaviours import Avoid
from amigo_env.cli import main
from amigo_env.envs.core import AmigoEnv
from amigo_env.recording import Log, LogWriter, read_log
from amigo_env.robot import Robot
from amigo_env.state import Pose
from backends.sim.backend import SimBackend
from backends.sim.geometry import Geometry
from backends.sim.world import World
from slam.carmen import import_carmen
from slam.live import LiveSlam
from slam.localization import ContinuousLocalizer, LocalizationConfig
from slam.mapping import map_log, start_transform, trajectory_metrics
from slam.offline import rectilinear_for
from slam.particle_filter import ParticleFilterConfig
from slam.pose_graph import PoseGraphConfig
from slam.record import record, record_sim
from slam.rectilinear import RectilinearConfig, WallCompass, correct_log
from slam.sensor_model import SonarModel
from slam.wrapper import SlamObservation

DATA = Path(__file__).resolve().parents[1] / "data"
SHARED = next(
    (
        p / "shared" / "data"
        for p in Path(__file__).resolve().parents[3:5]
        if (p / "shared").is_dir()
    ),
    Path("/nonexistent"),
)
"""The shared real logs, next to the checkout or to its worktrees' directory."""


def with_drift(poses: np.ndarray, deg_per_m: float) -> np.ndarray:
    """Odometry (n, 3) whose heading turns by ``deg_per_m`` more per metre travelled."""
    steps = np.diff(poses[:, :2], axis=0)
    travelled = np.concatenate([[0.0], np.cumsum(np.hypot(*steps.T))])
    extra = np.radians(deg_per_m * travelled / 1000.0)
    c, s = np.cos(extra[1:]), np.sin(extra[1:])
    turned = np.column_stack([c * steps[:, 0] - s * steps[:, 1], s * steps[:, 0] + c * steps[:, 1]])
    out = poses.copy()
    out[1:, :2] = poses[0, :2] + np.cumsum(turned, axis=0)
    out[:, 2] = (poses[:, 2] + np.degrees(extra) + 180.0) % 360.0 - 180.0
    return out


def in_world(log: Log, odometry: np.ndarray) -> np.ndarray:
    """Odometry poses (n, 3) seen from the log's start pose, in the world frame."""
    x0, y0, th0 = start_transform(log) or (0.0, 0.0, 0.0)
    a = math.radians(th0)
    c, s = math.cos(a), math.sin(a)
    x, y = odometry[:, 0], odometry[:, 1]
    return np.column_stack([x0 + c * x - s * y, y0 + s * x + c * y, odometry[:, 2] + th0])


@pytest.fixture(scope="module")
def exact_room1(tmp_path_factory: pytest.TempPathFactory) -> Log:
    """Nine simulated minutes in room1 (rectilinear) with exact odometry."""
    path = Path(tmp_path_factory.mktemp("rectilinear")) / "room1.jsonl"
    return read_log(record_sim(path, world="room1", minutes=9.0, seed=3, odometry="none"))


def hexagon() -> World:
    """A hexagonal room (walls 60 deg apart) around a triangular island: no right angles."""

    def polygon(radius: float, sides: int, turn_deg: float) -> list[tuple[float, ...]]:
        corners = [
            (
                radius * math.cos(math.radians(turn_deg + 360.0 * i / sides)),
                radius * math.sin(math.radians(turn_deg + 360.0 * i / sides)),
            )
            for i in range(sides)
        ]
        return [(*corners[i], *corners[(i + 1) % sides]) for i in range(sides)]

    walls = np.array(polygon(3000.0, 6, 0.0) + polygon(800.0, 3, 90.0))
    return World("hexagon", Geometry(walls), Pose(-1800.0, 0.0, 90.0))


@pytest.mark.parametrize("deg_per_m", [1.0, -0.7])
def test_recovers_an_injected_heading_drift(exact_room1: Log, deg_per_m: float) -> None:
    odometry = with_drift(exact_room1.poses, deg_per_m)
    corrected, compass = correct_log(
        odometry, exact_room1.sonar, SonarModel(exact_room1.sonar_poses)
    )
    raw = trajectory_metrics(in_world(exact_room1, odometry), exact_room1.true_poses)
    fixed = trajectory_metrics(in_world(exact_room1, corrected), exact_room1.true_poses)
    assert compass.drifts
    assert fixed["ate_rmse_mm"] < 0.8 * raw["ate_rmse_mm"]
    # Once the walls have shown the drift (by the last third), the heading follows the truth.
    late = 2 * len(odometry) // 3
    raw = trajectory_metrics(in_world(exact_room1, odometry)[late:], exact_room1.true_poses[late:])
    fixed = trajectory_metrics(
        in_world(exact_room1, corrected)[late:], exact_room1.true_poses[late:]
    )
    assert fixed["heading_rmse_deg"] < 0.15 * raw["heading_rmse_deg"]
    # The filter learns the drift's sign and most of its size (the correction undoes it).
    assert 0.5 < -compass.drift_deg_per_m / deg_per_m < 1.4


def test_leaves_exact_odometry_alone(exact_room1: Log) -> None:
    corrected, compass = correct_log(
        exact_room1.poses, exact_room1.sonar, SonarModel(exact_room1.sonar_poses)
    )
    assert len(compass.wall_runs) >= 10  # walls were seen, and found to agree with odometry
    assert not compass.drifts
    np.testing.assert_allclose(corrected, exact_room1.poses, atol=1e-6)


def test_leaves_a_world_without_right_angles_alone(tmp_path: Path) -> None:
    with SimBackend("amigo-sh", hexagon(), seed=1, odometry="default") as backend:
        log = read_log(record(backend, tmp_path / "hexagon.jsonl", 6.0))
    odometry = with_drift(log.poses, 1.0)
    corrected, compass = correct_log(odometry, log.sonar, SonarModel(log.sonar_poses))
    assert len(compass.wall_runs) >= 10
    turned = np.abs((corrected[:, 2] - odometry[:, 2] + 180.0) % 360.0 - 180.0)
    assert turned.max() < 1.0


def test_streaming_matches_the_whole_log(exact_room1: Log) -> None:
    sensor = SonarModel(exact_room1.sonar_poses)
    odometry = with_drift(exact_room1.poses, 1.0)
    compass = WallCompass(sensor)
    streamed = []
    for pose, ranges in zip(odometry, exact_room1.sonar, strict=True):
        streamed.append(compass.correct(pose, ranges))
        # Between sweeps: the same correction; at the sweep's own odometry, the same pose.
        np.testing.assert_array_equal(compass.corrected(pose), streamed[-1])
    # One filter from no drift, deciding as it goes: what a compass fed sweep by sweep does.
    online = RectilinearConfig(drift_hypotheses=1, whole_log_decision=False)
    np.testing.assert_array_equal(
        np.array(streamed), correct_log(odometry, exact_room1.sonar, sensor, online)[0]
    )
    assert compass.reference_deg is not None and -45.0 <= compass.reference_deg < 45.0


def test_the_whole_log_corrects_the_path_before_the_walls_decide(exact_room1: Log) -> None:
    sensor = SonarModel(exact_room1.sonar_poses)
    odometry = with_drift(exact_room1.poses, 1.0)
    online = RectilinearConfig(drift_hypotheses=1, whole_log_decision=False)
    paths = {}
    for name, config in (("online", online), ("whole log", RectilinearConfig())):
        corrected, compass = correct_log(odometry, exact_room1.sonar, sensor, config)
        assert compass.drifts
        paths[name] = corrected
    # Until the walls make the online compass decide, it leaves the odometry as it is; from
    # the whole log, the correction grows from the start to what the walls ask for by then.
    turned = np.abs((paths["online"][:, 2] - odometry[:, 2] + 180.0) % 360.0 - 180.0)
    early = int(np.argmax(turned > 1e-9))
    assert early > 20
    truth = exact_room1.true_poses
    errors = {
        name: trajectory_metrics(in_world(exact_room1, path)[:early], truth[:early])
        for name, path in paths.items()
    }
    assert errors["whole log"]["heading_rmse_deg"] < 0.5 * errors["online"]["heading_rmse_deg"]
    raw = trajectory_metrics(in_world(exact_room1, odometry), truth)
    whole = trajectory_metrics(in_world(exact_room1, paths["whole log"]), truth)
    assert whole["ate_rmse_mm"] < 0.5 * raw["ate_rmse_mm"]


def test_the_drift_hypotheses_leave_exact_odometry_alone(exact_room1: Log) -> None:
    # Every initial drift but none has the walls less likely than exact odometry does.
    corrected, compass = correct_log(
        exact_room1.poses,
        exact_room1.sonar,
        SonarModel(exact_room1.sonar_poses),
        RectilinearConfig(drift_hypotheses=21),
    )
    assert not compass.drifts and compass.decided is None
    np.testing.assert_allclose(corrected, exact_room1.poses, atol=1e-6)


def _prior_alone(log: Log, config: RectilinearConfig) -> dict:
    """The metrics of ``log``'s odometry corrected by the heading prior alone (no localization)."""
    return map_log(log, config=LocalizationConfig(enabled=False), rectilinear=config).metrics


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared real logs are not here")
def test_csail_drifts_past_45_deg_before_its_first_wall(tmp_path: Path) -> None:
    # On the CSAIL log the robot meets its first wall under 1 m after 52 m, its odometry (seed 1)
    # 45 deg off by then: from no drift the axes are fixed on the wrong side.
    source = SHARED / "csail-corrected.log.gz"
    log = read_log(
        import_carmen(source, tmp_path / "csail.jsonl", odometry_noise="default", seed=1)
    )
    online = RectilinearConfig(drift_hypotheses=1, whole_log_decision=False)
    ratios = {
        name: _prior_alone(log, config)["ate_ratio"]
        for name, config in (("online", online), ("whole log", RectilinearConfig()))
    }
    assert ratios["whole log"] < 0.7 < ratios["online"]
    exact = read_log(import_carmen(source, tmp_path / "exact.jsonl", odometry_noise="none"))
    assert _prior_alone(exact, RectilinearConfig())["ate_rmse_mm"] < 1.0


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared real logs are not here")
def test_a_wall_near_the_next_axis_is_not_taken_for_this_one(tmp_path: Path) -> None:
    # CSAIL with the published LabMate's odometry error: the sonars trace a wall every 25 m or
    # so, the correction grows uncertain between them, and a gate wider than 22.5 deg takes a
    # wall for the neighbouring axis (the correction jumped 32 deg the wrong way at 159 m).
    source = SHARED / "csail-corrected.log.gz"
    noise = "labmate-borenstein1996"
    log = read_log(import_carmen(source, tmp_path / "csail.jsonl", odometry_noise=noise, seed=1))
    ratios = {
        cap: _prior_alone(log, RectilinearConfig(max_innovation_deg=cap))["ate_ratio"]
        for cap in (22.5, 45.0)
    }
    assert ratios[22.5] < 0.5 and ratios[45.0] > 0.9


def test_sparse_walls_are_traced_from_longer_echoes(tmp_path: Path) -> None:
    # The first 80 scans of Freiburg 101: no wall within 1 m, five within 3 m. From perfect
    # odometry two of them, seen at once, lie 13 deg off the axes and make drift 15.7 nats more
    # likely than exact odometry: the longer echoes need the stronger evidence to correct.
    source = DATA / "freiburg-101-excerpt.log.gz"
    exact = read_log(import_carmen(source, tmp_path / "exact.jsonl", odometry_noise="none"))
    sensor = SonarModel(exact.sonar_poses)
    _, near = correct_log(exact.poses, exact.sonar, sensor, RectilinearConfig(sparse_range_mm=None))
    assert near.wall_runs == [] and near.max_range_mm == sensor.in_range_mm
    corrected, far = correct_log(exact.poses, exact.sonar, sensor)
    assert far.max_range_mm == RectilinearConfig().sparse_range_mm and len(far.wall_runs) >= 4
    assert not far.drifts
    np.testing.assert_allclose(corrected, exact.poses, atol=1e-6)
    weak = RectilinearConfig(sparse_min_evidence_nats=RectilinearConfig().min_evidence_nats)
    assert correct_log(exact.poses, exact.sonar, sensor, weak)[1].drifts


@pytest.mark.skipif(not SHARED.is_dir(), reason="the shared real logs are not here")
@pytest.mark.parametrize("name", ["orebro", "freiburg-101"])
def test_the_sparse_logs_are_corrected_from_longer_echoes(name: str, tmp_path: Path) -> None:
    # Orebro's sonars trace 4 walls within 1 m in 221 m, Freiburg 101's none: at the published
    # LabMate's odometry error (seed 1) the prior left both as odometry had them.
    source = SHARED / f"{name}-corrected.log.gz"
    noise = "labmate-borenstein1996"
    log = read_log(import_carmen(source, tmp_path / "log.jsonl", odometry_noise=noise, seed=1))
    ratios = {
        sparse: _prior_alone(log, RectilinearConfig(sparse_range_mm=sparse))["ate_ratio"]
        for sparse in (None, 3000.0)
    }
    assert ratios[3000.0] < 0.3 and ratios[None] > 0.99
    exact = read_log(import_carmen(source, tmp_path / "exact.jsonl", odometry_noise="none"))
    metrics = map_log(exact).metrics
    assert metrics["wall_range_mm"] == 3000.0 and metrics["wall_runs"] >= 10
    assert metrics["ate_rmse_mm"] < 1.0


def test_the_command_line_sets_the_sparse_wall_range(tmp_path: Path, capsys) -> None:
    log = import_carmen(DATA / "freiburg-101-excerpt.log.gz", tmp_path / "log.jsonl", seed=1)
    ranges = {}
    for value in (None, "0", "2000"):
        out = tmp_path / str(value)
        flag = [] if value is None else ["--sparse-wall-range-mm", value]
        assert main(["slam", str(log), "--out", str(out), "--no-progress", *flag]) == 0
        ranges[value] = json.loads((out / "metrics.json").read_text())["wall_range_mm"]
    assert ranges == {
        None: 3000.0,
        "0": SonarModel(read_log(log).sonar_poses).in_range_mm,
        "2000": 2000.0,
    }
    capsys.readouterr()
    args = ["slam", str(log), "--out", str(tmp_path / "bad"), "--no-progress"]
    assert main([*args, "--sparse-wall-range-mm", "-5"]) == 2
    assert "--sparse-wall-range-mm must be >= 0 mm" in capsys.readouterr().err
    assert main([*args, "--no-rectilinear", "--sparse-wall-range-mm", "2000"]) == 2
    assert "applies only with the rectilinear prior" in capsys.readouterr().err


@pytest.mark.parametrize("name", ["intel", "seattle", "csail", "orebro", "freiburg-101"])
def test_the_real_log_excerpts_are_not_made_worse(name: str, tmp_path: Path) -> None:
    log = read_log(import_carmen(DATA / f"{name}-excerpt.log.gz", tmp_path / "log.jsonl", seed=1))
    metrics = _prior_alone(log, RectilinearConfig())
    assert metrics["ate_rmse_mm"] <= metrics["odometry_ate_rmse_mm"] + 1.0
    if name in ("intel", "seattle", "csail"):  # walls seen at 1 m and less: a clear gain
        assert metrics["wall_runs_accepted"] >= 5
        assert metrics["ate_rmse_mm"] < 0.7 * metrics["odometry_ate_rmse_mm"]


@pytest.fixture(scope="module")
def drifting_log(exact_room1: Log, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The exact room1 recording with odometry drifting 1 deg per metre, as a file."""
    path = Path(tmp_path_factory.mktemp("rectilinear")) / "drifting.jsonl"
    odometry = with_drift(exact_room1.poses, 1.0)
    with LogWriter(path, dict(exact_room1.header)) as writer:
        for t, pose, ranges, truth in zip(
            exact_room1.times, odometry, exact_room1.sonar, exact_room1.true_poses, strict=True
        ):
            writer.write(t, pose, ranges, truth)
    return path


def test_the_command_line_flag(drifting_log: Path, tmp_path: Path, capsys) -> None:
    runs = {}
    for flag in ([], ["--rectilinear"]):
        out = tmp_path / ("rectilinear" if flag else "raw")
        assert main(["slam", str(drifting_log), "--out", str(out), "--no-localization", *flag]) == 0
        runs[bool(flag)] = json.loads((out / "metrics.json").read_text())
    assert runs[False]["rectilinear"] is None and "wall_runs" not in runs[False]
    assert runs[True]["rectilinear"]["min_evidence_nats"] == RectilinearConfig().min_evidence_nats
    assert runs[True]["wall_runs_accepted"] > 0
    assert runs[True]["ate_rmse_mm"] < 0.8 * runs[False]["ate_rmse_mm"]
    assert runs[True]["odometry_ate_rmse_mm"] == runs[False]["odometry_ate_rmse_mm"]
    capsys.readouterr()
    args = ["slam", str(drifting_log), "--out", str(tmp_path), "--method", "thesis"]
    assert main([*args, "--rectilinear"]) == 2
    assert "--rectilinear does not apply to --method thesis" in capsys.readouterr().err


def test_the_wrapper_feeds_the_corrected_odometry() -> None:
    inner = AmigoEnv("wander", world="room1", seed=3, action_mode="velocity")
    env = SlamObservation(inner, rectilinear=True)
    model = inner.model
    avoid = Avoid(model, velocity=300.0)  # along the walls, so that the sonars trace them
    try:
        _, info = env.reset(seed=3)
        sweeps = [(info["odometry_pose"].as_array(), info["sonar_mm"])]
        for _ in range(300):
            speed, turn = avoid(info["sonar_mm"])
            action = np.array([speed / model.vel_max, turn / model.rot_vel_max], np.float32)
            _, _, terminated, truncated, info = env.step(action)
            sweeps.append((info["odometry_pose"].as_array(), info["sonar_mm"]))
            if terminated or truncated:
                break
        assert env.compass is not None and env.compass.wall_runs
        # The same sweeps through a compass and a localizer of our own: the same estimate.
        compass = WallCompass(env.sensor)
        localizer = ContinuousLocalizer(env.sensor, env.config)
        for odometry, ranges in sweeps:
            fed = compass.correct(odometry, ranges)
            localizer.add_sweep(fed, ranges)
        x, y, th = localizer.estimate(fed)[0]
        assert (info["slam_pose"].x, info["slam_pose"].y, info["slam_pose"].th) == pytest.approx(
            (x, y, th)
        )
    finally:
        env.close()
    with pytest.raises(ValueError, match="rectilinear must be"):
        SlamObservation(inner, rectilinear="yes")  # type: ignore[arg-type]


def test_live_slam_with_the_prior_leaves_exact_odometry_alone() -> None:
    with Robot("sim", world="room1", seed=2, odometry="none") as robot:
        slam = LiveSlam(
            robot.model,
            localization=LocalizationConfig(enabled=False),
            rectilinear=RectilinearConfig(),
        )
        robot.avoid(300)
        for _ in range(600):
            robot.sleep(100)
            slam.update(robot.snapshot())
        assert slam.compass is not None and len(slam.compass.wall_runs) >= 3
        assert slam.error_mm is not None and slam.error_mm < 1.0


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("max_residual_mm", 0.0),
        ("max_gap_mm", -1.0),
        ("min_points", 1),
        ("min_points", 2.5),
        ("min_resultant", 1.5),
        ("max_turn_deg", 90.0),
        ("gate_sigmas", math.nan),
        ("max_innovation_deg", 50.0),
        ("outlier_share", 1.0),
        ("max_range_mm", 0.0),
        ("sparse_range_mm", 0.0),
        ("min_walls_per_m", -0.1),
        ("sparse_min_evidence_nats", math.inf),
        ("heading_walk_deg_per_sqrt_m", -0.1),
        ("min_runs", 0),
        ("drift_hypotheses", 0),
        ("drift_hypotheses", 4),
        ("whole_log_decision", 1),
    ],
)
def test_bad_settings_name_the_field(field: str, value: float) -> None:
    with pytest.raises(ValueError, match=f"RectilinearConfig.{field} "):
        RectilinearConfig(**{field: value})


def test_each_method_gets_its_settings() -> None:
    # The particle filter's particles draw their own drift: the correction reaches them at once.
    assert rectilinear_for(ParticleFilterConfig()).max_slew_deg_per_m is None
    assert rectilinear_for(PoseGraphConfig()) == RectilinearConfig()
    assert rectilinear_for(LocalizationConfig()) == RectilinearConfig()


def test_the_default_method_maps_after_the_prior(drifting_log: Path, tmp_path: Path) -> None:
    log = read_log(drifting_log)
    default = map_log(log).metrics
    assert default["wall_runs_accepted"] > 0
    assert "wall_runs" not in map_log(log, config=LocalizationConfig()).metrics
    assert map_log(log, rectilinear=None).metrics["ate_rmse_mm"] == pytest.approx(
        map_log(log, config=LocalizationConfig()).metrics["ate_rmse_mm"]
    )
    runs = {}
    for name, flags in (
        ("ours", []),
        ("ours, no prior", ["--no-rectilinear"]),
        ("thesis", ["--method", "thesis"]),
        ("rbpf", ["--method", "rbpf"]),
    ):
        out = tmp_path / name.replace(", ", "-")
        assert main(["slam", str(drifting_log), "--out", str(out), "--no-progress", *flags]) == 0
        runs[name] = json.loads((out / "metrics.json").read_text())
    assert runs["ours"]["rectilinear"] == dataclasses.asdict(RectilinearConfig())
    assert runs["ours"]["wall_runs_accepted"] == default["wall_runs_accepted"]
    assert runs["ours"]["ate_rmse_mm"] < 0.5 * runs["ours, no prior"]["ate_rmse_mm"]
    for name in ("ours, no prior", "thesis", "rbpf"):
        assert runs[name]["rectilinear"] is None


def test_the_wrapper_takes_the_prior_for_the_default_method() -> None:
    def prior(**kwargs: object) -> RectilinearConfig | None:
        env = SlamObservation(AmigoEnv("wander", world="room1", seed=3), **kwargs)  # type: ignore[arg-type]
        env.close()
        return env.rectilinear

    assert prior() == RectilinearConfig()
    assert prior(rectilinear=False) is None
    assert prior(method="thesis") is None
    assert prior(method="rbpf") is None
    assert prior(localization=LocalizationConfig()) is None
