"""pliant's browser GUI (``pliant gui``): pose the elastic object by dragging it and watch the
robot follow, live. Built on viser; bound to 127.0.0.1 by default.

- :class:`GuiApp`: the viser server, the scene and the panel.
- :class:`ShapingSession`: what is being edited (targets, centre-line, undo, optimizer),
  independent of the drawing, and usable from scripts and tests.
- :class:`StreamLink`: start/stop EGM streaming of the optimizer's joints to the simulated or
  real controller.
- :class:`GripEditor`: the grip regions picked in the panel's Grips tab, and the scene file
  that records them.
"""

from .app import GuiApp
from .grips import GripEditor
from .session import ShapingSession
from .streaming import StreamLink

__all__ = ["GuiApp", "GripEditor", "ShapingSession", "StreamLink"]
