"""Every service reads its settings through the one loader: names, typed values, clear errors."""
import pytest

from bikvil_controller.settings import ControllerSettings
from bikvil_ingest.settings import IngestSettings
from bikvil_learner.settings import Settings as LearnerSettings
from bikvil_shared.config import BusConfig
from bikvil_tracking.settings import TrackingSettings


def test_learner_thresholds_at_run_time(tmp_path):
    f = tmp_path / "learner.toml"
    f.write_text("[pce]\np2p_spread = 0.12\n[grasp]\nneighbours = 30\n")
    s = LearnerSettings.load({"BIKVIL_LEARNER_SETTINGS": str(f), "BIKVIL_LEARNER_GRASP_CONTACT_DISTANCE": "0.05",
                              "BIKVIL_LEARNER_BATCH_WAIT": "1.5", "BIKVIL_LEARNER_VMP_N_KERNELS": "12"})
    assert (s.pce.p2p_spread, s.grasp.neighbours, s.grasp.contact_distance) == (0.12, 30, 0.05)
    assert s.service.batch_wait == 1.5 and s.vmp.n_kernels == 12
    assert "pce.p2p_spread" in s.flat() and not any(k.startswith("service.") for k in s.flat())
    with pytest.raises(ValueError, match="BIKVIL_LEARNER_INVARIANCE_COMBINE='max' must be one of"):
        LearnerSettings.load({"BIKVIL_LEARNER_INVARIANCE_COMBINE": "max"})


def test_tracking_short_and_group_names():
    s = TrackingSettings.from_env({"BIKVIL_TRACKING_N_POINTS": "200", "BIKVIL_TRACKING_FLOW_FB_MAX_PX": "2",
                                   "BIKVIL_TRACKING_REACQUIRE": "off", "BIKVIL_TRACKING_SHARE_BY": "task"})
    assert (s.don.n_points, s.flow.fb_max_px, s.flow.reacquire, s.share_by) == (200, 2.0, False, "task")
    with pytest.raises(ValueError, match="BIKVIL_TRACKING_REACQUIRE='perhaps' is not a boolean"):
        TrackingSettings.from_env({"BIKVIL_TRACKING_REACQUIRE": "perhaps"})



def test_tracking_scene_settings_through_the_loader(tmp_path):
    from bikvil_tracking.scene import SceneSettings

    f = tmp_path / "scene.toml"
    f.write_text("max_cost = 6.5\n")
    s = SceneSettings.from_env({"BIKVIL_SCENE_SETTINGS": str(f), "BIKVIL_SCENE_UPRIGHT": "0",
                                "BIKVIL_SCENE_MIN_CLUSTER_PIXELS": "120"})
    assert (s.max_cost, s.upright, s.min_cluster_pixels) == (6.5, False, 120)   # "0" is off, not a true string
    with pytest.raises(ValueError, match="BIKVIL_SCENE_MAX_COST='lots' is not a number"):
        SceneSettings.from_env({"BIKVIL_SCENE_MAX_COST": "lots"})


def test_ingest_controller_recorder_bus():
    s = IngestSettings.from_env({"BIKVIL_INGEST_MAX_UPLOAD_MB": "3", "BIKVIL_INGEST_REPUBLISH_ON_START": "no"})
    assert s.max_upload_bytes == 3 << 20 and s.republish_on_start is False
    with pytest.raises(ValueError, match="BIKVIL_INGEST_REPUBLISH_ON_START='maybe'"):
        IngestSettings.from_env({"BIKVIL_INGEST_REPUBLISH_ON_START": "maybe"})
    c = ControllerSettings.load({"BIKVIL_PLANT": "mujoco", "BIKVIL_HEARTBEAT_TIMEOUT": "0.5",
                                 "BIKVIL_CONTROLLER_STATE_RATE": "80"})
    assert (c.service.plant, c.runner.heartbeat_timeout, c.service.state_rate) == ("mujoco", 0.5, 80.0)
    with pytest.raises(ValueError, match="BIKVIL_HEARTBEAT_TIMEOUT='soon'"):
        ControllerSettings.load({"BIKVIL_HEARTBEAT_TIMEOUT": "soon"})
    b = BusConfig.from_env({"BIKVIL_ZENOH_MODE": "client", "BIKVIL_ZENOH_CONNECT": "tcp/a:1,tcp/b:2",
                            "BIKVIL_ZENOH_MULTICAST": "on"})
    assert (b.mode, b.connect, b.multicast) == ("client", ["tcp/a:1", "tcp/b:2"], True)
    with pytest.raises(ValueError, match="BIKVIL_ZENOH_MODE='mesh'"):
        BusConfig.from_env({"BIKVIL_ZENOH_MODE": "mesh"})


def test_learner_cli_settings_file_is_checked(tmp_path):
    import typer
    from typer.testing import CliRunner

    from bikvil_learner.cli import register
    app = typer.Typer()
    register(app)
    f = tmp_path / "learner.toml"
    f.write_text('[pce]\np2p_spread = "wide"\n')
    r = CliRunner().invoke(app, ["learn", str(tmp_path), "--settings", str(f)])
    assert r.exit_code != 0 and "pce.p2p_spread='wide' is not a number" in r.output and "Traceback" not in r.output
    f.write_text('[pce]\nno_such_threshold = 1\n')
    r = CliRunner().invoke(app, ["learn", str(tmp_path), "--settings", str(f)])
    assert r.exit_code != 0 and "unknown setting" in r.output
