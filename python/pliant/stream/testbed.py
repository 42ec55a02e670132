"""A streamer and a simulated controller wired together on 127.0.0.1, for running without hardware."""

from __future__ import annotations

import contextlib
from typing import Callable, Iterator, Sequence

from .simulator import SimulatedController
from .streamer import EgmStreamer


@contextlib.contextmanager
def loopback(sim: dict | None = None, filter_ports: bool = True,
             route: Callable[[tuple[int, int]], Sequence[int]] | None = None,
             **streamer_options) -> Iterator[tuple[EgmStreamer, SimulatedController]]:
    """A started streamer and simulated controller wired together on 127.0.0.1 (free ports).

    The controller judges the references against the streamer's limits; the streamer accepts
    only the controller's ports unless filter_ports is False (then any port of 127.0.0.1, the
    session's binding alone keeping strangers out). route maps the streamer's (left, right)
    ports to the ports the simulated arms send to (``lambda p: (p[0], p[0])`` puts the right arm
    on the left arm's port). Leaving the block stops the streamer smoothly, then the controller.

    >>> with pliant.stream.loopback(sim={"loss": 0.2}) as (streamer, controller):
    ...     streamer.wait_for_session()
    ...     streamer.set_target(pliant.stream.YUMI_HOME + 0.1)
    """
    sim_options = dict(sim or {})
    arms = streamer_options.get("arms", ("left", "right"))
    sim_options.setdefault("arms", arms)
    controller = SimulatedController(bind_address="127.0.0.1", sensor_address="127.0.0.1", **sim_options)
    for fixed in ("bind_address", "controller_address", "controller_ports"):
        if fixed in streamer_options:
            raise ValueError(f"loopback() sets {fixed} itself")
    streamer_options.setdefault("ports", (0, 0))
    streamer = EgmStreamer(bind_address="127.0.0.1", controller_address="127.0.0.1",
                           controller_ports=controller.ports if filter_ports else (0, 0), **streamer_options)
    for arm in streamer.arms:
        controller.set_reference_limits(arm, streamer.limits(arm))
    try:
        streamer.start()
        controller.connect(route(streamer.ports) if route else streamer.ports)
        controller.start()
        yield streamer, controller
    finally:
        streamer.stop()  # smoothly, while the controller still answers
        controller.stop()
