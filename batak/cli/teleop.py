"""``batak teleop``: kinematic and control checks of a rig (no study data involved)."""

from __future__ import annotations

import json
import math
from dataclasses import asdict
from pathlib import Path

import typer

from batak.cli.common import console

app = typer.Typer(help="Teleoperation: mapping offsets and robot step responses for a rig.",
                  no_args_is_help=True)
RIG_HELP = "Rig file (default: the built-in rig_default.toml)."


@app.command("offsets")
def offsets(
    rig: Path = typer.Option(None, help=RIG_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print the table as JSON."),
) -> None:
    """Orientational offset of the robot's nondimensional path vs the human's, per mapping.

    The paper's experiment: the forearm swept horizontally in the frontal plane at
    theta_H2 = 45 deg and at 0 deg, read through the rig's linkage with a yaw-roll shoulder
    gimbal (eq. 1 exact) and a roll-yaw one (the D frame twists about the pitch axis); angles
    in degrees, dH1..dH3 = change of theta_H1..3 over the sweep.
    """
    from batak.teleop.offset import format_offsets, orientation_offsets
    from batak.teleop.rig import load_rig

    r = load_rig(rig)
    rows = orientation_offsets(r.human, r.robot, r.linkage)
    typer.echo(json.dumps(rows, indent=2) if as_json else format_offsets(rows))


@app.command("steps")
def steps(
    rig: Path = typer.Option(None, help=RIG_HELP),
    as_json: bool = typer.Option(False, "--json", help="Print the metrics as JSON."),
) -> None:
    """Step response of each robot DoF: rise time, overshoot, settling time, steady-state error.

    Steps of 0.3 rad (yaw, roll) and 0.5 rad (pitch, elbow) through the transmission, the PD
    controller and the simulated arm; settling into +-2 % of the target ("never" if friction
    stops the joint outside it).
    """
    from batak.teleop.rig import load_rig
    from batak.teleop.step_response import robot_step_responses

    metrics = {k: asdict(v) for k, v in robot_step_responses(load_rig(rig)).items()}
    if as_json:
        typer.echo(json.dumps(metrics, indent=2))
        return
    for dof, m in metrics.items():
        settle = m["settling_time"]
        settle = "never" if math.isnan(settle) else f"{settle * 1e3:.1f} ms"
        console.print(f"{dof:>10}: rise {m['rise_time'] * 1e3:6.1f} ms  overshoot "
                      f"{m['overshoot'] * 100:5.1f} %  settling {settle:>9}  steady-state error "
                      f"{m['steady_state_error'] * 100:5.2f} %")


@app.command("emulate")
def emulate(
    rig: Path = typer.Option(..., help="Rig file with [[robot.bus]] tables."),
    out: Path = typer.Option(None, help="Where to write the emulated rig file (default: a "
                             "temporary folder)."),
) -> None:
    """Serve the rig's serial actuator buses from emulated actuators, for manual rehearsal.

    Prints each bus's pty and the rig file that points at them; run the robot section with
    --teleop source=sim,robot=<that file> in another terminal. Ctrl-C stops the emulators.
    """
    import time

    from batak.teleop.actuators.emulate import EmulatedRig

    with EmulatedRig(rig, out) as emu:
        for n, bus in emu.buses.items():
            typer.echo(f"robot.bus[{n}]: emulated on {bus.path}")
        typer.echo(f"rig file: {emu.path}")
        typer.echo(f"run: batak run --section robot --teleop source=sim,robot={emu.path}")
        try:
            while all(b.proc.poll() is None for b in emu.buses.values()):
                time.sleep(0.2)
        except KeyboardInterrupt:
            pass
        for n, bus in emu.buses.items():
            for line in bus.events:
                typer.echo(f"robot.bus[{n}]: {line}")
