"""Screenshots of the 3-D replays in the real Rerun viewer, headless: the figures of the replay
sections of docs/training.md and docs/docking.md.

    python benchmarks/replay_screenshot.py            # both figures, into docs/figures/
    python benchmarks/replay_screenshot.py --only dock --out /tmp/shots

What it does: ``formation-evaluate`` writes the recordings (``dock --env FormationDock6DOF-v0
--rerun`` and ``pd --rerun``, into a temporary folder), then ``rerun.Viewer.spawn(headless=
True)`` starts rerun-sdk's own viewer without a window (its ``--headless`` mode, an offscreen
egui harness) on a copy of each recording whose default blueprint is the shot's (the
recording's own layout, :func:`agents.replay_dock.dock_blueprint` /
:func:`agents.replay.blueprint`, with a fixed camera, the side panels collapsed and no
legends), sets the time cursor and saves the viewer's screenshot (PNG, quantized to 256
colours with Pillow).

Needs the replay extra (rerun-sdk 0.47) and a graphics adapter for the viewer: a GPU, or Mesa's
software rasterizer without one (Debian: ``apt-get install mesa-vulkan-drivers``, the lavapipe
Vulkan driver; the viewer then warns "Software rasterizer detected"; both shots took about 2
minutes, the evaluations included, on a shared 2-core machine). Without an adapter the viewer
fails with "No graphics adapter was found" (rerun-sdk's docs). Nothing here is a test or a CI
step.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: the shots: (evaluate's arguments, the time shown [s], the camera: eye position and look
#: target [m] (the 3-D view's root frame: LVLH, x up), the blueprint's maker)
SHOTS = {
    "dock": (["dock", "--env", "FormationDock6DOF-v0", "-n", "2", "--seed", "0"], 560.0,
             ((22.0, -42.0, 30.0), (0.0, -14.0, 0.0)), "dock"),
    "formation": (["pd", "-n", "2", "--seed", "0", "--env-kwargs", "max_episode_steps:600"],
                  300.0, ((18.0, -40.0, 125.0), (50.0, 30.0, 25.0)), "formation"),
}
#: the window [logical points] and the file names under --out
WINDOW = "1600x900"
FILES = {"dock": "replay_rerun_dock.png", "formation": "replay_rerun_formation.png"}


def record(name: str, folder: Path) -> Path:
    """Write the recording of shot ``name`` with formation-evaluate; its path."""
    from agents.evaluate import main

    args, *_ = SHOTS[name]
    path = folder / f"{name}.rrd"
    main([*args, "--no-plots", "--no-floor", "-o", str(folder / name), "--rerun", str(path)])
    return path


def shot_recording(name: str, path: Path, folder: Path) -> Path:
    """The recording at ``path`` again, with the shot's blueprint as its default (the
    recording's own layout, :func:`agents.replay_dock.dock_blueprint` /
    :func:`agents.replay.blueprint`, with the shot's camera, the side panels collapsed and no
    legends): the chunks of its recording store copied into a new .rrd; its path. (A
    separate .rbl file opened beside the recording did not always win over the recording's own
    default blueprint.)"""
    import rerun as rr
    import rerun.blueprint as rrb

    from agents import replay, replay_dock

    chunks = list(rr.chunk.RrdReader(path).stream().to_chunks())
    episodes = sorted({int(c.entity_path.split("/")[1].split("_")[1]) for c in chunks
                       if c.entity_path.startswith("/episode_")})
    _, _, camera, kind = SHOTS[name]
    eye = rrb.EyeControls3D(kind=rrb.Eye3DKind.Orbital, position=camera[0],
                            look_target=camera[1], eye_up=(1.0, 0.0, 0.0))
    make = replay_dock.dock_blueprint if kind == "dock" else replay.blueprint
    shot = folder / f"{name}_shot.rrd"
    rec = rr.RecordingStream(replay.APPLICATION_ID)
    rec.save(shot, default_blueprint=make(episodes, eye=eye, collapse_panels=True,
                                          legends=False))
    rec.send_chunks(chunks)
    rec.flush()
    rec.disconnect()
    return shot


def screenshot(rrd: Path, t: float, out: Path, port: int, settle: float) -> None:
    """Start the headless viewer on ``rrd`` (given on its command line), show time ``t`` [s]
    and save the whole viewer to ``out`` (the viewer writes it; same machine)."""
    import rerun as rr

    viewer = rr.Viewer.spawn(headless=True, port=port, hide_welcome_screen=True,
                             extra_args=["--window-size", WINDOW, str(rrd)])
    try:
        time.sleep(settle)
        viewer.set_time(timeline="sim_time", duration=t, play_state="paused")
        time.sleep(settle)
        out.parent.mkdir(parents=True, exist_ok=True)
        viewer.save_screenshot(str(out.resolve()))
    finally:
        viewer.quit()


def shrink(path: Path, colors: int) -> None:
    """Rewrite the PNG at ``path`` with an adaptive palette of ``colors`` colours (Pillow)."""
    from PIL import Image

    with Image.open(path) as image:
        small = image.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    small.save(path, optimize=True)


def main(argv=None) -> list[Path]:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--only", choices=sorted(SHOTS), action="append",
                   help="only this shot (repeatable; default: all)")
    p.add_argument("--out", type=Path, default=ROOT / "docs" / "figures",
                   help="the folder of the PNGs (default: docs/figures)")
    p.add_argument("--port", type=int, default=9877, help="the viewer's gRPC port")
    p.add_argument("--colors", type=int, default=256,
                   help="quantize the PNG to this many colours (a smaller file; 0: as the "
                        "viewer wrote it; default: 256)")
    p.add_argument("--settle", type=float, default=4.0,
                   help="seconds to wait for the viewer to load and paint (default: 4)")
    args = p.parse_args(argv)
    written = []
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name in args.only or SHOTS:
            rrd = record(name, folder)
            out = args.out / FILES[name]
            screenshot(shot_recording(name, rrd, folder), SHOTS[name][1], out, args.port,
                       args.settle)
            if args.colors:
                shrink(out, args.colors)
            print(f"wrote {out}")
            written.append(out)
    return written


if __name__ == "__main__":
    main()
