"""``axxb simulate``: the paper's data generators, written as files that solve reads."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import click

from axxb_cli.cli.options import (
    GENERATORS,
    MAX_SPREAD,
    SPREAD_WHY,
    FiniteFloat,
    motions_per_set_option,
    sigma_option,
)
from axxb_cli.errors import AxxbError

SIM_FORMATS = ("csv", "bag", "ros2", "ros2-mcap", "mcap")
#: Topics of the two streams in the log formats.
HAND_TOPIC = "/hand/pose"
EYE_TOPIC = "/eye/pose"
#: header.frame_id of the two topics (the frames the poses are given in).
HAND_REFERENCE_FRAME = "base"
EYE_REFERENCE_FRAME = "world"
#: File (or, for ROS 2, directory) names of the log formats inside --out.
LOG_NAMES = {"bag": "sim.bag", "mcap": "sim.mcap", "ros2": "sim_ros2", "ros2-mcap": "sim_ros2_mcap"}


def parse_transform(value: str | None, what: str) -> Any:
    """A 4x4 transform from ``wx,wy,wz,vx,vy,vz`` (a twist, exp of Eq. 16's (omega, v))
    or from a YAML/JSON file with key ``X`` (4x4) or ``twist`` (6 numbers)."""
    import numpy as np

    from axxb_cli.core import se3

    if value is None:
        return None
    path = Path(value)
    if path.exists():
        import yaml

        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except (OSError, UnicodeDecodeError, yaml.YAMLError) as err:
            raise AxxbError(f"{path}: cannot read {what} from it: {err}") from None
        if isinstance(data, dict) and "X" in data:
            from axxb_cli.io.writers import read_truth

            return read_truth(path)
        if isinstance(data, dict) and "twist" in data:
            data = data["twist"]
        try:
            twist = np.asarray(data, dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            twist = np.zeros(0)
        if twist.shape != (6,) or not np.isfinite(twist).all():
            raise AxxbError(
                f"{path}: {what} must be given as key X (4x4 list) or twist (6 numbers)"
            )
        return se3.exp(twist)
    try:
        twist = np.array([float(v) for v in value.replace(" ", "").split(",")])
    except ValueError:
        twist = np.zeros(0)
    if twist.shape != (6,) or not np.isfinite(twist).all():
        raise click.BadParameter(
            f"{value!r} is neither an existing file nor six numbers wx,wy,wz,vx,vy,vz",
            param_hint=f"'--{what.lower()}'",
        )
    return se3.exp(twist)


def _check_outputs_not_inputs(out: Path, fmt: str, inputs: dict[str, str | None]) -> None:
    """Refuse an --out whose files would overwrite a --x / --b0 file of this run."""
    from axxb_cli.io.writers import check_output_not_input

    given = [(option, value) for option, value in inputs.items() if value and Path(value).exists()]
    if not given:
        return
    names = ["A.csv", "B.csv"] if fmt == "csv" else [LOG_NAMES[fmt]]
    for name in [*names, "truth.yaml"]:
        check_output_not_input(out / name, given, option="--out")


@click.command(short_help="Simulate motion sets with the paper's generators.")
@click.option(
    "--generator",
    type=click.Choice(GENERATORS),
    default="eq44",
    show_default=True,
    help="eq44: translation then rotation noise (Eq. 44); eq45: Gaussian in se(3) (Eq. 45).",
)
@motions_per_set_option("Number of motions per set.", command="simulate")
@sigma_option("Spread sigma of Eqs. (44)/(45) (a variance in Eq. 45).")
@click.option(
    "--scramble",
    type=click.FloatRange(0.0, 1.0),
    default=0.3,
    show_default=True,
    help="Fraction of B entries moved so that exactly they lose their partner.",
)
@click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=None,
    help="Random seed (default: a fresh one, recorded in truth.yaml).",
)
@click.option(
    "--x",
    "x_value",
    metavar="TWIST|FILE",
    help="Ground truth X as wx,wy,wz,vx,vy,vz (exp of the twist) or a YAML/JSON "
    "file with key X (4x4) or twist. Default: exp of a random unit twist.",
)
@click.option(
    "--b0",
    "b0_value",
    metavar="TWIST|FILE",
    help="Baseline B0 of Eqs. (44)/(45), same forms as --x. Default: random.",
)
@click.option(
    "--noise-rot",
    type=FiniteFloat(minimum=0.0, max_abs=MAX_SPREAD, why=SPREAD_WHY),
    default=0.0,
    show_default=True,
    metavar="RAD",
    help="Sensor noise: std of the rotation part (rad), in se(3).",
)
@click.option(
    "--noise-trans",
    type=FiniteFloat(minimum=0.0, max_abs=MAX_SPREAD, why=SPREAD_WHY),
    default=0.0,
    show_default=True,
    metavar="LENGTH",
    help="Sensor noise: std of the translation part, in se(3).",
)
@click.option(
    "--format",
    "fmt",
    type=click.Choice(SIM_FORMATS),
    default="csv",
    show_default=True,
    help="csv: A.csv and B.csv (motions); bag / ros2 / ros2-mcap "
    f"/ mcap: one log with pose topics {HAND_TOPIC} and {EYE_TOPIC}.",
)
@click.option(
    "--out", "out_dir", required=True, metavar="DIR", help="Output directory (created if missing)."
)
def simulate(
    generator: str,
    n: int,
    sigma: float,
    scramble: float,
    seed: int | None,
    x_value: str | None,
    b0_value: str | None,
    noise_rot: float,
    noise_trans: float,
    fmt: str,
    out_dir: str,
) -> None:
    """Simulate {A_i}, {B_j} as in the paper's Sec. IV and write them with their truth.

    B_i are drawn around the baseline B0 with Eq. (44) or (45), A_i = X B_i X^-1 (Eq. 46),
    a fraction of the B_j is scrambled (moved so that it loses its partner), and optional
    Gaussian noise exp(noise) is applied to every A_i and B_j.

    CSV output: DIR/A.csv and DIR/B.csv (one motion per row, t = 1..n, first line
    '# axxb kind: motions'). Log output: absolute poses P_0 = I at t = 0 and P_i = A_i at
    t = i (likewise for B), so that the motions relative to the first pose are the A_i
    and B_j. DIR/truth.yaml holds X, the parameters and the seed.

    \b
    Examples:
      axxb simulate --seed 7 --out sim
      axxb solve sim/A.csv sim/B.csv --truth sim/truth.yaml
      axxb simulate --generator eq45 --scramble 1 --noise-rot 0.001 --out noisy
      axxb simulate --format mcap --seed 1 --out simlog
      axxb solve simlog/sim.mcap simlog/sim.mcap --a-topic /hand/pose \\
          --b-topic /eye/pose --truth simlog/truth.yaml
    """
    import numpy as np

    from axxb_cli.cli.console import note
    from axxb_cli.core import se3
    from axxb_cli.core import simulate as sim
    from axxb_cli.core.stream import PoseStream
    from axxb_cli.io.report import transform_summary
    from axxb_cli.io.writers import stream_csv_text, to_yaml, write_atomic

    X_given = parse_transform(x_value, "X")
    B0_given = parse_transform(b0_value, "B0")
    if seed is None:
        seed = int(np.random.SeedSequence().entropy) % (2**32)  # type: ignore[arg-type]
    rng = np.random.default_rng(seed)
    X = X_given if X_given is not None else sim.random_transform(rng)
    B0 = B0_given if B0_given is not None else sim.random_transform(rng)
    A, B = sim.generate(generator, n, sigma, X, B0, rng)
    B = sim.scramble(B, scramble, rng)
    A = sim.add_noise(A, noise_rot, noise_trans, rng)
    B = sim.add_noise(B, noise_rot, noise_trans, rng)

    out = Path(out_dir)
    _check_outputs_not_inputs(out, fmt, {"--x": x_value, "--b0": b0_value})
    if out.exists() and not out.is_dir():
        raise AxxbError(f"{out}: exists and is not a directory; give --out a directory")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise AxxbError(f"{out}: cannot create the output directory: {err.strerror}") from None

    truth: dict[str, Any] = transform_summary(X)
    truth["x_twist"] = se3.log(X).tolist()
    truth["B0"] = B0.tolist()
    truth["parameters"] = {
        "generator": generator,
        "n": n,
        "sigma": sigma,
        "scramble": scramble,
        "noise_rot": noise_rot,
        "noise_trans": noise_trans,
        "seed": seed,
    }
    truth["format"] = fmt
    t_motions = np.arange(1, n + 1, dtype=np.float64)
    if fmt == "csv":
        a_text = stream_csv_text(PoseStream(t_motions, A, kind="motions"), kind_line=True)
        b_text = stream_csv_text(PoseStream(t_motions, B, kind="motions"), kind_line=True)
        truth["files"] = {"a": "A.csv", "b": "B.csv"}
        solve_hint = f"axxb solve {out / 'A.csv'} {out / 'B.csv'} --truth {out / 'truth.yaml'}"
        truth_text = to_yaml(truth)
        write_atomic(out / "A.csv", a_text)
        write_atomic(out / "B.csv", b_text)
    else:
        from axxb_cli.io.logwriters import write_log

        t_poses = np.arange(0, n + 1, dtype=np.float64)
        eye4 = np.eye(4)[None]
        streams = {
            HAND_TOPIC: PoseStream(
                t_poses, np.concatenate([eye4, A]), frame_id=HAND_REFERENCE_FRAME
            ),
            EYE_TOPIC: PoseStream(t_poses, np.concatenate([eye4, B]), frame_id=EYE_REFERENCE_FRAME),
        }
        log = out / LOG_NAMES[fmt]
        truth["files"] = {"log": LOG_NAMES[fmt], "a_topic": HAND_TOPIC, "b_topic": EYE_TOPIC}
        solve_hint = (
            f"axxb solve {log} {log} --a-topic {HAND_TOPIC} --b-topic {EYE_TOPIC} "
            f"--truth {out / 'truth.yaml'}"
        )
        truth_text = to_yaml(truth)
        write_log(
            log,
            streams,
            fmt,
            msgtype="PoseStamped",
            frame_id={HAND_TOPIC: HAND_REFERENCE_FRAME, EYE_TOPIC: EYE_REFERENCE_FRAME},
        )
    write_atomic(out / "truth.yaml", truth_text)
    note(f"wrote {n} motions per set to {out}{os.sep} (seed {seed}); solve with:")
    click.echo(f"  {solve_hint}", err=True)
