"""The xArm6 at the SDK boundary: the fake has XArmAPI's exact calls, and every fault a lab
fears ends the trial as aborted (never a success), stops the arm and keeps what was finished.

The fake controller (:mod:`comgrasp.lab.fake_xarm`) stands where the SDK's ``XArmAPI`` stands;
the cameras are librealsense playing back recordings of the twin (tests/lab_rehearsal.py).
"""

from __future__ import annotations

import inspect
import math
import os
import signal
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from comgrasp.dataset.session import open_session
from comgrasp.lab.fake_xarm import FakeFaults, FakeXArmAPI, fake_factory
from comgrasp.lab.lab_file import LabFileError, load_lab_file
from comgrasp.lab.lab_session import plan_lab_session, run_lab_session
from comgrasp.lab.xarm_driver import (
    ArmFault,
    GripperSettings,
    MotionRefused,
    SafetyLimits,
    XArmDriver,
    connect_arm,
    controller_error_text,
)
from comgrasp.robot import kinematics as kin
from lab_rehearsal import make_rehearsal
from test_lab_realsense import cli


def test_the_fake_has_the_installed_sdks_names_signatures_and_properties() -> None:
    from xarm.wrapper import XArmAPI

    public = [n for n in vars(FakeXArmAPI) if not n.startswith("_")] + ["__init__"]
    assert len(public) >= 20
    for name in public:
        mine, theirs = (
            inspect.getattr_static(FakeXArmAPI, name),
            inspect.getattr_static(XArmAPI, name),
        )
        assert isinstance(mine, property) == isinstance(theirs, property), name
        if not isinstance(mine, property):
            assert inspect.signature(mine) == inspect.signature(theirs), name


def test_error_codes_are_named_as_the_sdk_names_them() -> None:
    assert controller_error_text(31) == "Collision Caused Abnormal Current"
    assert controller_error_text(23) == "Joints Angle Exceed Limit"


@pytest.fixture(scope="module")
def rehearsal(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return make_rehearsal(tmp_path_factory.mktemp("lab"), trials=4, validate=1).lab_file


def _record(lab_file: Path, out: Path, faults: FakeFaults | None = None, **kw: object) -> object:
    return run_lab_session(load_lab_file(lab_file), out, arm_factory=fake_factory(faults), **kw)


def _statuses(out: Path) -> list[str]:
    return open_session(out).trials["status"].to_list()


def test_a_controller_error_mid_motion_aborts_the_trial_and_stops_the_arm(
    rehearsal: Path, tmp_path: Path
) -> None:
    # motions 1, 2 are homes; each trial moves SAFE, GRASP, lifts, homes: 8 is trial 1's GRASP
    result = _record(rehearsal, tmp_path / "s", FakeFaults(error_at_motion=8))
    assert result.stopped_by.startswith("arm 192.168.1.208: controller error 31 (Collision")
    assert result.aborted == ((1, result.stopped_by),)
    assert _statuses(tmp_path / "s") == ["complete", "aborted"]
    row = open_session(tmp_path / "s").trials.row(1, named=True)
    assert "controller error 31" in row["detail"] and row["stable"] is None


def test_a_lost_connection_is_an_aborted_trial_and_a_stop(rehearsal: Path, tmp_path: Path) -> None:
    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, faults=FakeFaults(drop_at_motion=4), **kwargs))
        return made[0]

    result = run_lab_session(load_lab_file(rehearsal), tmp_path / "s", arm_factory=factory)
    assert "connection lost during set_servo_angle (GRASP of trial 0)" in result.stopped_by
    assert _statuses(tmp_path / "s") == ["aborted"]
    assert made[0].log.stops >= 1  # the SDK's stop was called (it may not reach the arm)


def test_a_gripper_that_does_not_close_is_a_fault_not_a_drop(
    rehearsal: Path, tmp_path: Path
) -> None:
    result = _record(rehearsal, tmp_path / "s", FakeFaults(gripper_stuck=True))
    assert "gripper did not close: at 850 after closing from 850" in result.stopped_by
    assert _statuses(tmp_path / "s") == ["aborted"]


def test_a_joint_limit_refusal_skips_the_trial_and_the_session_goes_on(
    rehearsal: Path, tmp_path: Path
) -> None:
    result = _record(rehearsal, tmp_path / "s", FakeFaults(joint_limit_at_motion=3))
    assert result.stopped_by == "done"
    assert result.aborted[0][0] == 0 and "code -7 (joint limit)" in result.aborted[0][1]
    assert _statuses(tmp_path / "s") == ["aborted", "complete", "complete", "complete", "complete"]


def _driver(limits: SafetyLimits | None = None) -> tuple[XArmDriver, FakeXArmAPI]:
    api = FakeXArmAPI("1.2.3.4", do_not_open=False)
    return XArmDriver(api, limits or SafetyLimits(), GripperSettings(), address="1.2.3.4"), api


def test_targets_outside_the_limits_are_refused_before_anything_is_sent() -> None:
    driver, api = _driver()
    home = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)
    before = api.get_servo_angle()[1]
    beyond = home.copy()
    beyond[3] = math.radians(400.0)
    with pytest.raises(MotionRefused, match=r"joint 4 at 400.0 deg is outside"):
        driver.move_joints(beyond, None, "test")
    low = kin.base_from_tcp(home)
    low[2, 3] = -0.05
    with pytest.raises(MotionRefused, match=r"TCP z = -50.0 mm is outside the workspace"):
        driver.move_joints(home, low, "below the table")
    assert api.log.motions == 0 and api.get_servo_angle()[1] == before  # refused, not clipped
    with pytest.raises(MotionRefused, match="lift refused"):
        _driver(SafetyLimits(workspace_mm=((150, 700), (-400, 400), (5, 200))))[0].lift(0.1, home)


def test_speed_caps_beyond_the_arm_are_refused_in_one_line(rehearsal: Path, tmp_path: Path) -> None:
    with pytest.raises(ValueError, match=r"joint_speed_deg_s 500.0: must lie in \(0, 180.0\]"):
        SafetyLimits(joint_speed_deg_s=500.0)
    document = yaml.safe_load(rehearsal.read_text())
    document["arm"]["tcp_speed_mm_s"] = 5000
    document["arm"]["speed"] = 1
    bad = tmp_path / "lab.yaml"
    bad.write_text(yaml.safe_dump(document))
    with pytest.raises(LabFileError, match=r"lab.yaml: arm: tcp_speed_mm_s 5000.0: must lie"):
        load_lab_file(bad)
    document["arm"]["tcp_speed_mm_s"] = 50
    bad.write_text(yaml.safe_dump(document))
    with pytest.raises(LabFileError, match=r"arm.speed: unknown key"):
        load_lab_file(bad)


def test_an_address_where_no_controller_answers_fails_in_one_line(
    rehearsal: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    start = time.monotonic()
    with pytest.raises(ArmFault, match=r"^arm 127.0.0.1: no controller answers"):
        connect_arm("127.0.0.1", timeout_s=3.0)  # the real SDK: nothing listens there
    assert time.monotonic() - start < 6.0
    out = tmp_path / "never"
    code = cli(
        [
            "record",
            "--cell",
            "xarm",
            "--config",
            str(rehearsal),
            "--out",
            str(out),
            "--arm",
            "127.0.0.1",
        ]
    )
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: arm 127.0.0.1: no controller answers (connect socket failed)"]
    assert not out.exists()


def test_the_first_motion_waits_for_a_yes(rehearsal: Path, tmp_path: Path) -> None:
    asked: list[str] = []

    def no(what: str) -> bool:
        asked.append(what)
        return False

    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, **kwargs))
        return made[0]

    out = tmp_path / "s"
    with pytest.raises(ArmFault, match=r"the first motion \(home before the session\) was not"):
        run_lab_session(load_lab_file(rehearsal), out, arm_factory=factory, confirm=no)
    assert asked == ["home before the session"] and made[0].log.motions == 0
    assert not out.exists()


def test_ctrl_c_stops_the_arm_first_and_keeps_the_finished_trials(
    rehearsal: Path, tmp_path: Path
) -> None:
    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, motion_s=0.05, **kwargs))
        return made[0]

    def interrupt_during_trial_1() -> None:
        while not made or made[0].log.motions < 8:
            time.sleep(0.005)
        os.kill(os.getpid(), signal.SIGINT)

    threading.Thread(target=interrupt_during_trial_1, daemon=True).start()
    result = run_lab_session(load_lab_file(rehearsal), tmp_path / "s", arm_factory=factory)
    assert result.stopped_by == "Ctrl-C"
    assert made[0].log.stops >= 1 and made[0].log.calls.index("emergency_stop") > 0
    statuses = _statuses(tmp_path / "s")
    assert statuses[0] == "complete" and statuses[-1] == "aborted"
    assert "SIGINT received" in open_session(tmp_path / "s").trials["detail"].to_list()[-1]
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # handlers restored


def test_dry_run_plans_every_candidate_and_moves_nothing(
    rehearsal: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, **kwargs))
        return made[0]

    header, plans = plan_lab_session(load_lab_file(rehearsal), arm_factory=factory)
    assert "perception: bar_a_center matched" in header
    assert [p.valid for p in plans] == [True, True, True, False, False]
    assert all(any(m.startswith("GRASP [") for m in p.motions) for p in plans if p.valid)
    assert made[0].log.motions == 0 and "motion_enable" not in made[0].log.calls
    from comgrasp.cli import lab_cmds

    out = tmp_path / "never"
    lab_cmds.record_cell(
        "xarm",
        out,
        rehearsal,
        arm=None,
        dry_run=True,
        yes=False,
        overwrite=False,
        arm_factory=fake_factory(),
    )
    printed = capsys.readouterr().out
    assert printed.startswith("dry run (nothing moves): arm 192.168.1.208")
    assert "3 of 5 candidates pass every check" in printed and not out.exists()


def test_the_example_lab_file_is_a_valid_one(repo_root: Path) -> None:
    config = load_lab_file(repo_root / "examples" / "xarm-lab.yaml")
    assert (config.in_hand.stream.width, config.in_hand.stream.height) == (424, 240)
    assert config.in_hand.serial and config.scene.serial and config.hand_eye.source
    assert config.limits.joint_violation(config.home_deg) is None


def test_a_motion_whose_path_leaves_the_box_is_refused() -> None:
    """Both ends inside, the joint-space path outside: refused before anything is sent."""
    home = np.asarray(kin.HOME_Q_RAD, dtype=np.float64)
    turned = home.copy()
    turned[0] = math.radians(170.0)  # base turned round: the TCP sweeps out to y = +370 mm
    box = SafetyLimits(workspace_mm=((-700, 700), (-100, 200), (5, 600)))
    driver, api = _driver(box)
    driver.check_target(turned, None, "turn")  # the end alone is inside
    with pytest.raises(
        MotionRefused,
        match=r"turn refused on the way \(\d+%\): turn: TCP y = 2\d\d.\d mm is outside",
    ):
        driver.move_joints(turned, None, "turn")
    assert api.log.motions == 0


def test_every_motion_goes_at_the_capped_speed_and_warnings_are_reported(
    rehearsal: Path, tmp_path: Path
) -> None:
    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, faults=FakeFaults(warn_code=11), **kwargs))
        return made[0]

    config = load_lab_file(rehearsal)
    result = run_lab_session(config, tmp_path / "s", arm_factory=factory)
    lim = config.limits
    caps = {
        "set_servo_angle": (lim.joint_speed_deg_s, lim.joint_acc_deg_s2),
        "set_position": (lim.tcp_speed_mm_s, lim.tcp_acc_mm_s2),
    }
    assert len(made[0].log.speeds) == made[0].log.motions > 10
    assert all((speed, acc) == caps[call] for call, speed, acc in made[0].log.speeds)
    assert result.warnings and "warning 11 (Current controller cache is full)" in result.warnings[0]


def test_record_cell_prints_the_session_and_exits_1_on_a_fault(
    rehearsal: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import typer

    from comgrasp.cli import lab_cmds

    run: dict[str, Any] = {"arm": None, "dry_run": False, "yes": True, "overwrite": False}
    lab_cmds.record_cell("xarm", tmp_path / "ok", rehearsal, arm_factory=fake_factory(), **run)
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("5 trials of 5 finished, 0 aborted ->") and last.endswith(
        "stopped: done"
    )
    with pytest.raises(typer.Exit) as stopped:
        lab_cmds.record_cell(
            "xarm",
            tmp_path / "bad",
            rehearsal,
            arm_factory=fake_factory(FakeFaults(error_at_motion=4)),
            **run,
        )
    assert stopped.value.exit_code == 1
    out = capsys.readouterr().out
    assert "aborted: trial 0: arm 192.168.1.208: controller error 31" in out
    assert _statuses(tmp_path / "bad") == ["aborted"]


def test_the_twins_options_are_refused_with_the_real_cell(
    rehearsal: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    args = ["record", "--cell", "xarm", "--config", str(rehearsal), "--out", str(tmp_path / "s")]
    assert cli([*args, "--trials", "3"]) == 2
    assert capsys.readouterr().err.strip() == (
        "error: record --cell xarm: --trials is the twin's; the lab file's session section sets it"
    )
    assert not (tmp_path / "s").exists()


def test_an_error_from_before_is_refused_not_cleared(rehearsal: Path, tmp_path: Path) -> None:
    made: list[FakeXArmAPI] = []

    def factory(*args: object, **kwargs: object) -> FakeXArmAPI:
        made.append(FakeXArmAPI(*args, faults=FakeFaults(error_at_start=22), **kwargs))
        return made[0]

    with pytest.raises(ArmFault, match=r"reports error 22 \(Self-Collision Error\) from before"):
        run_lab_session(load_lab_file(rehearsal), tmp_path / "s", arm_factory=factory)
    assert "clean_error" not in made[0].log.calls and made[0].log.motions == 0
    assert not (tmp_path / "s").exists() and made[0].log.calls[-1] == "disconnect"
