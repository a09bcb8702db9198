"""The plate twin from Python: a 4 x 4 Peltier plate rig with its camera.

Run a scenario, read a recording into numpy, calibrate, identify, replay
through the fault detector, and close your own loop around the twin::

    import plate_twin

    rec = plate_twin.run("scenarios/paper-step.toml", set={"grid.nx": 20, "grid.ny": 20})
    rec.time, rec.points            # (N,) s and (N, 16) deg C
    rec.frames[1000:2000]           # reads those frames only

    with plate_twin.Twin(model="reduced") as rig:   # TCLab-style
        rig.command([2000] * 16)    # PWM counts -4000..4000
        y = rig.advance(1 / 8.7)    # the 16 point temperatures, deg C

Errors are the twin's own messages: ValueError for bad input (naming the
key, channel or value), OSError for files. Long calls release the GIL and
stop on Ctrl-C. See help(plate_twin.Twin), help(plate_twin.Recording).
"""

from ._native import Frames, Recording, Twin, calibrate, identify, open, replay, run, score

__all__ = ["Frames", "Recording", "Twin", "calibrate", "identify", "open", "replay", "run", "score"]
