"""The GUI with another robot's URDF: the community YuMi description, whose visual meshes are
absent and whose package:// collision meshes stand in, drawn in a real headless Chromium."""

from __future__ import annotations

import io
import shutil
import time
from pathlib import Path

import numpy as np
import pytest

import pliant
from pliant import scenes
from pliant.gui import GuiApp
from pliant.robots import YUMI_REFERENCE, Robot

ORU = Path(__file__).resolve().parents[3] / "shared" / "oru_yumi_description"
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
pytestmark = pytest.mark.skipif(not (ORU / "urdf" / "yumi.urdf").is_file(), reason="community YuMi description not present")


def oru_scene():
    """The bar between the community YuMi's gripper bases, placed where pliant's grasp frames
    are in its reference pose (the description has no grasp frames)."""
    oru = Robot.from_urdf(ORU / "urdf" / "yumi.urdf")
    yumi = pliant.robots.yumi()
    q0 = np.array([YUMI_REFERENCE[yumi.joint_names.index(n)] if n in yumi.joint_names else 0.015
                   for n in oru.joint_names])
    targets = {f"gripper_{s}_base": yumi.link_pose(YUMI_REFERENCE, f"gripper_{s}_grasp") for s in "lr"}
    ik = oru.inverse_kinematics(targets, q0=q0)
    assert ik.success, ik
    return scenes.robot_bar(oru, ("gripper_l_base", "gripper_r_base"), theta0=ik.q, name="oru_yumi")


def wait_for(predicate, timeout=30.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if predicate():
            return True
        time.sleep(0.05)
    return predicate()


def left_of_panel(img):
    return img[:, : int(0.6 * img.shape[1])]


def grey_pixels(img):
    return int(np.sum((np.ptp(img, axis=2) < 0.04) & (img.mean(axis=2) > 0.3) & (img.mean(axis=2) < 0.93)))


def test_community_yumi_is_drawn_from_its_meshes():
    import matplotlib.image
    from playwright.sync_api import sync_playwright

    assert CHROMIUM is not None, "Debian's chromium is needed for the GUI tests (.ci/setup.sh installs it)"
    scene = oru_scene()
    shots = {}
    with sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=[
            "--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader"])
        try:
            for label, make in (("community", lambda: scene), ("pliant", scenes.yumi_bar)):
                app = GuiApp(make(), port=0).start()
                try:
                    if label == "community":
                        # every link with geometry is drawn from a mesh file: the coarse collision
                        # mesh, as the fine visual meshes are not in the description
                        assert len(app.drawn_meshes) == 21
                        assert all("/meshes/" in p and "coarse" in p for p in app.drawn_meshes)
                    page = browser.new_page(viewport={"width": 1200, "height": 800})
                    errors = []
                    page.on("pageerror", lambda e: errors.append(str(e)))
                    page.goto(app.url)
                    page.wait_for_function(  # the scene's canvas, not one of the page's 0 x 0 ones
                        "() => [...document.querySelectorAll('canvas')].some(c => c.width > 0 && c.height > 0)",
                        timeout=60000)
                    assert wait_for(lambda: len(app.server.get_clients()) == 1)

                    def shot():  # swiftshader draws the meshes in software: slow on a loaded machine
                        return left_of_panel(matplotlib.image.imread(
                            io.BytesIO(page.screenshot(timeout=120000)), format="png")[..., :3])

                    # the meshes arrive and are drawn (21 of them take a while on a loaded machine):
                    # the picture is taken once two frames in a row show the same robot
                    last = []

                    def settled():
                        last.append(shot())
                        return (len(last) > 1 and grey_pixels(last[-1]) > 5000
                                and abs(grey_pixels(last[-1]) - grey_pixels(last[-2])) <= 0.01 * grey_pixels(last[-1]))

                    wait_for(settled, 90.0)
                    shots[label] = last[-1]
                    page.close()
                    assert not errors, errors
                finally:
                    app.close()
        finally:
            browser.close()
    community, own = grey_pixels(shots["community"]), grey_pixels(shots["pliant"])
    assert community > 5000, f"the community YuMi is not visible ({community} grey pixels)"
    # the real robot's body and arms are not pliant's boxes and cylinders: the pictures differ
    differ = np.mean(np.abs(shots["community"] - shots["pliant"]).max(axis=2) > 0.1)
    assert differ > 0.02, f"the two robots look the same ({differ:.1%} of the pixels differ)"


@pytest.mark.parametrize("args, message", [
    (["--urdf", "x.urdf"], "--urdf needs --grasp-links"),
    (["--grasp-links", "a", "b"], "go with --urdf"),
    (["--urdf", "x.urdf", "--grasp-links", "a", "b", "--scene", "frame"], "--urdf makes a bar scene"),
])
def test_cli_gui_urdf_bad_arguments(args, message, capsys):
    from pliant.cli import main

    with pytest.raises(SystemExit) as e:
        main(["gui", "--duration", "1"] + args)
    assert e.value.code == 2
    assert message in capsys.readouterr().err
