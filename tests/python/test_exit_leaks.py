"""Nothing pliant made outlives the interpreter: a script that leaves scenes, objectives with
Python terms, controllers, streamers or the GUI alive at its end exits without nanobind's
"leaked instances" report (which lists the C++ objects never destroyed)."""

from __future__ import annotations

import socket
import subprocess
import sys
import textwrap

import pytest

USER_TERM = """
import numpy as np
import pliant

class Height(pliant.control.UserTerm):
    def __init__(self):
        super().__init__("height", True)
    def value(self, x, theta):
        return 0.0
    def gradient(self, x, theta):
        return np.zeros(len(x)), np.zeros(len(theta))

scene = pliant.scenes.yumi_bar()
"""

SCRIPTS = {
    # the term class's methods hold this module's globals, which hold the objective holding the term
    "objective_with_python_term": USER_TERM + "objective = scene.objective(Height())\n",
    "controller_with_python_term": USER_TERM + "ctl = pliant.control.Controller(scene, terms=[Height()])\n",
    "running_controller_with_python_term": USER_TERM + """
ctl = pliant.control.Controller(scene, terms=[Height()]).start()
ctl.set_target(scene.nearest_node([0.45, 0.0, 0.35]), [0.45, 0.0, 0.37])
""",
    "scene_and_stability_barrier": """
import pliant
scene = pliant.scenes.yumi_bar()
ctl = pliant.control.Controller(scene, stability_threshold=3000.0)
objective = scene.objective(scene.stability_barrier(3000.0))
""",
    # its event thread holds the streamer
    "streamer_with_event_callback_left_running": """
import pliant
streamer = pliant.stream.EgmStreamer(ports=(0, 0), bind_address="127.0.0.1", controller_address="127.0.0.1",
                                     on_state_change=lambda event: None).start()
""",
    # its drawing threads hold the app, its session and controller
    "gui_left_open": """
import sys
import pliant
from pliant.gui import GuiApp
app = GuiApp(pliant.scenes.yumi_bar(), port=int(sys.argv[1])).start()
app.session.add_target(10)
""",
}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("name", SCRIPTS)
def test_nothing_leaks_at_exit(name):
    out = subprocess.run([sys.executable, "-c", textwrap.dedent(SCRIPTS[name]), str(free_port())],
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "leaked" not in out.stderr, out.stderr
