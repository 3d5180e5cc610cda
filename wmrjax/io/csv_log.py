"""Robot logs as CSV files: one row per sample under the header `CSV_COLUMNS` (plus
`TARGET_COLUMNS` when the target is logged, and `TARGET_VELOCITY_COLUMNS` when its velocity
is too)."""

import csv

import numpy as np

from wmrjax.io.robot_log import RobotLog

# the CSV header: t s, x m, y m, theta rad, wheel speeds rad/s, torques N·m (right, left)
CSV_COLUMNS = ("t", "x", "y", "theta", "wheel_speed_r", "wheel_speed_l", "torque_r", "torque_l")
TARGET_COLUMNS = ("target_x", "target_y")  # m, optional
TARGET_VELOCITY_COLUMNS = ("target_vx", "target_vy")  # m/s, optional, with the target


def read_csv(path) -> RobotLog:
    """The `RobotLog` in a CSV file: a header naming `CSV_COLUMNS` (units: s, m, m, rad,
    rad/s, rad/s, N·m, N·m) and, if the target was logged, `TARGET_COLUMNS` (m) and,
    if its velocity was too, `TARGET_VELOCITY_COLUMNS` (m/s), in any order, then one
    row per sample. Other columns are ignored; θ is unwrapped.
    Blank lines are skipped; every error names the file's line (the header's is 1)."""
    with open(path, newline="") as file:
        reader = csv.reader(file)
        numbered = [(reader.line_num, row) for row in reader if row]
    header = [name.strip() for name in numbered[0][1]] if numbered else []
    data = numbered[1:]
    missing = [name for name in CSV_COLUMNS if name not in header]
    if missing:
        raise ValueError(
            f"{path}: missing column(s) {', '.join(missing)}; the header needs "
            f"{','.join(CSV_COLUMNS)} (and {','.join(TARGET_COLUMNS)} for a target)"
        )
    optional = []
    for group, what in (
        (TARGET_COLUMNS, "a target"),
        (TARGET_VELOCITY_COLUMNS, "the target's velocity"),
    ):
        present = [name in header for name in group]
        if any(present) and not all(present):
            raise ValueError(f"{path}: {what} needs both columns {', '.join(group)}")
        optional.append(all(present))
    with_target, with_velocity = optional
    if with_velocity and not with_target:
        raise ValueError(
            f"{path}: columns {', '.join(TARGET_VELOCITY_COLUMNS)} need the target's "
            f"{', '.join(TARGET_COLUMNS)}"
        )
    names = CSV_COLUMNS + (TARGET_COLUMNS if with_target else ())
    names += TARGET_VELOCITY_COLUMNS if with_velocity else ()
    repeated = [name for name in names if header.count(name) > 1]
    if repeated:
        raise ValueError(f"{path}: column(s) {', '.join(repeated)} appear more than once")
    for line, row in data:
        if len(row) != len(header):
            raise ValueError(f"{path}: line {line} has {len(row)} fields, the header {len(header)}")
    columns = {name: _column(path, data, header.index(name), name) for name in names}

    def pair(a: str, b: str) -> np.ndarray:
        return np.stack([columns[a], columns[b]], axis=1)

    pose = np.stack([columns["x"], columns["y"], columns["theta"]], axis=1)
    target = pair(*TARGET_COLUMNS) if with_target else None
    velocity = pair(*TARGET_VELOCITY_COLUMNS) if with_velocity else None
    lines = [line for line, _ in data]
    try:
        return RobotLog.of(
            columns["t"],
            pose,
            pair("wheel_speed_r", "wheel_speed_l"),
            pair("torque_r", "torque_l"),
            target,
            lines,
            target_velocity=velocity,
        )
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _column(path, numbered: list[tuple[int, list[str]]], index: int, name: str) -> np.ndarray:
    """The numbers in field `index` (column `name`) of the (line, row) pairs."""
    values = []
    for line, row in numbered:
        try:
            values.append(float(row[index]))
        except ValueError:
            raise ValueError(
                f"{path}: line {line}, column {name}: {row[index]!r} is not a number"
            ) from None
    return np.array(values, np.float64)


def write_csv(log: RobotLog, path) -> None:
    """Write `log` as `read_csv` reads it; floats as their shortest exact repr."""
    log.check()
    parts = [log.t[:, None], log.pose, log.wheel_speed, log.torque]
    header = list(CSV_COLUMNS)
    if log.target is not None:
        parts.append(log.target)
        header += TARGET_COLUMNS
    if log.target_velocity is not None:
        parts.append(log.target_velocity)
        header += TARGET_VELOCITY_COLUMNS
    table = np.concatenate([np.asarray(part, np.float64) for part in parts], axis=1)
    with open(path, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(header)
        writer.writerows([repr(value) for value in row] for row in table.tolist())
