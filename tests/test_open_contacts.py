"""The evaluator names what a contact reflex hit: the simulator's contacts at the last strong push (OpeningProbe)."""

from __future__ import annotations

import numpy as np

from artisg.eval.open_eval import CONTACT_SNAPSHOT_FORCE_N, OpeningProbe
from executor.robot_interface import RobotState


class _World:
    """A stand-in simulated world: a push on the hand at step 2, contacts only while it lasts."""

    model = data = None

    def __init__(self):
        self.k = 0

    def joint_position(self, name):
        return 0.0

    def send_command(self, command):
        self.k += 1
        push = self.k == 2
        return RobotState(0.001 * self.k, np.zeros(7), np.zeros(7), np.zeros(7),
                          np.array([2.0 * CONTACT_SNAPSHOT_FORCE_N if push else 1.0, 0.0, 0.0]), 0.08)

    def robot_contact_bodies(self):
        return [("panda/panda_link4_collision", "counter_top", "kitchen/counter_0")] if self.k == 2 else []


def test_the_probe_keeps_the_contacts_of_the_last_strong_push():
    probe = OpeningProbe(_World(), "joint", 0.0)
    for _ in range(4):
        probe.send_command(None)
    assert probe.contacts == ["panda/panda_link4_collision -> counter_top (kitchen/counter_0)"]
