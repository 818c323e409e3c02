"""The kinematic simulated gripper against the manual (Robotiq 3F manual, section 4.5 and its
Modbus examples), and resume() never moving fingers it was not asked to move."""

from __future__ import annotations

import pytest
from hardware_testlib import FakeClock, write

from gripstate.hardware.robotiq import RobotiqGripper
from gripstate.hardware.robotiq_registers import (
    ActivationStatus,
    FingerCommand,
    MotionStatus,
    ObjectStatus,
)
from gripstate.hardware.simulated import (
    SimulatedGripper,
    SimulatedGripperConfig,
    SimulatedGripperServer,
)


def activated(clock: FakeClock, **config) -> SimulatedGripper:
    sim = SimulatedGripper(SimulatedGripperConfig(**config), clock=clock)
    write(sim, activate=True)
    clock.sleep(sim.config.activation_time_s + 0.01)
    return sim


def test_activation_answers_0x31_0x00_as_in_the_manual():
    clock = FakeClock(50.0)
    sim = SimulatedGripper(clock=clock)
    write(sim, activate=True)
    assert sim.status_registers()[0] >> 8 == 0x11  # gACT 1, gIMC 1: activation in progress
    clock.sleep(sim.config.activation_time_s + 0.01)
    assert sim.status_registers()[0] == 0x3100  # gACT 1, gIMC 3; gSTA / gDT 0 with gGTO 0


def test_reactivating_a_closed_hand_opens_it_fully_before_done():
    clock = FakeClock(50.0)
    sim = activated(clock, activation_time_s=0.1, max_rate_counts_per_s=100.0)
    write(sim, activate=True, go=True, fingers={"A": FingerCommand(255, 255, 0)})
    clock.sleep(5.0)
    assert sim.status().positions() == [255, 255, 255]
    write(sim, activate=False)
    write(sim, activate=True)
    clock.sleep(1.0)  # far beyond activation_time_s, but 255 counts need 2.55 s at 100/s
    mid = sim.status()
    assert mid.activation == ActivationStatus.ACTIVATING and mid.motion == MotionStatus.MOVING
    assert 0 < mid.fingers["A"].position < 255
    clock.sleep(2.0)
    done = sim.status()
    assert done.activation == ActivationStatus.DONE and done.positions() == [0, 0, 0]


def test_echoes_repeat_the_written_bytes_with_rICF_0():
    """Manual example, step 5: only rPRA written, rICF = 0: gPRB = gPRC = 0 while B, C move."""
    clock = FakeClock(50.0)
    sim = activated(clock)
    write(sim, activate=True, go=True, fingers={"A": FingerCommand(200, 255, 255)})
    clock.sleep(0.1)
    status = sim.status()
    assert status.fingers["A"].requested == 200
    assert status.fingers["B"].requested == 0 and status.fingers["C"].requested == 0
    assert status.fingers["B"].position > 0 and status.fingers["C"].position > 0  # they follow A
    assert status.go and status.motion == MotionStatus.MOVING


def test_automatic_release_reports_gIMC_0_and_its_faults():
    clock = FakeClock(50.0)
    sim = activated(clock)
    write(sim, activate=True, go=True, fingers={"A": FingerCommand(150, 255, 0)})
    clock.sleep(2.0)
    write(sim, activate=True, auto_release=True, fingers={"A": FingerCommand(150, 255, 0)})
    clock.sleep(0.05)
    during = sim.status()
    assert during.activation == ActivationStatus.RESET and during.fault == 0x0B
    assert during.activated and not during.go  # gACT echoes rACT; gGTO 0 during the release
    clock.sleep(5.0)
    after = sim.status()
    assert after.fault == 0x0F and after.activation == ActivationStatus.RESET
    assert after.positions() == [0, 0, 0]


def test_resume_then_single_finger_move_never_opens_the_others():
    """A master that closed all fingers with rICF = 0 and rPRB = rPRC = 0 (as in the manual's
    example); then `move --finger A` from a fresh client must leave B and C where they are."""
    clock = FakeClock(50.0)
    sim = activated(clock, obstacles={"C": 90.0})
    write(sim, activate=True, go=True, fingers={"A": FingerCommand(150, 255, 200)})
    clock.sleep(3.0)
    before = sim.status()
    assert before.positions() == [150, 150, 90]
    assert before.fingers["C"].object == ObjectStatus.CONTACT_CLOSING
    with SimulatedGripperServer(sim, port=0) as server:
        g = RobotiqGripper.tcp("127.0.0.1", server.port, clock=clock, sleep=clock.sleep)
        with g:
            g.resume()
            final = g.move(60, finger="A", wait=True, timeout_s=5.0)
    assert final.positions() == [60, 150, 90]
    assert final.fingers["C"].object == ObjectStatus.CONTACT_CLOSING  # C still squeezes
    assert sim.command_registers() != []  # the server saw the write
    sent = g.last_command
    assert sent.individual_fingers and sent.fingers["B"].position == 150
    assert sent.fingers["C"].position == 150  # A's echo: a closing request beyond 90


@pytest.mark.parametrize("finger", ["B", "C"])
def test_resume_holds_free_fingers_at_their_positions(finger):
    clock = FakeClock(50.0)
    sim = activated(clock)
    write(sim, activate=True, go=True, fingers={"A": FingerCommand(120, 255, 0)})
    clock.sleep(3.0)
    with SimulatedGripperServer(sim, port=0) as server:
        with RobotiqGripper.tcp("127.0.0.1", server.port, clock=clock, sleep=clock.sleep) as g:
            g.resume()
            final = g.move(200, finger=finger, wait=True, timeout_s=5.0)
    others = [n for n in "ABC" if n != finger]
    assert all(final.fingers[n].position == 120 for n in others)
    assert final.fingers[finger].position == 200


def test_the_registers_and_the_typed_status_tell_the_same_state():
    # status_registers() packs the fields directly (the Modbus read); status() is the typed
    # form: both at every step of an activation, a close onto an obstacle and a release
    from gripstate.hardware.robotiq_registers import encode_status

    clock = FakeClock(50.0)
    sim = SimulatedGripper(SimulatedGripperConfig(activation_time_s=0.1), clock=clock)
    sim.set_obstacle("B", 120.0)
    steps = [dict(activate=True), dict(activate=True, go=True,
             fingers={"A": FingerCommand(200, 255, 10)}), dict(activate=True, auto_release=True)]
    seen = set()
    for cmd in steps:
        write(sim, **cmd)
        for _ in range(40):
            regs = sim.status_registers()
            assert regs == encode_status(sim.status())
            seen.add(regs[0] >> 8)
            clock.sleep(0.05)
    assert len(seen) >= 4  # the status byte moved through several states
