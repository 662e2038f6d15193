"""What a finished run prints and writes, the same for `dsa sim` and `dsa run`.

stdout: a summary table, or with --json exactly one JSON object. --out DIR: metrics.json
(the same object), timeseries.csv (t, r_error, ...) and robots.csv (t, id, gt_x, gt_y,
est_x, est_y, converged), from which anyone can recompute r_error.

Rules (outputs are never lost):
1. Every output path (--out, --rrd, --export-graph) is checked before the run starts: a
   directory that cannot be made or written, a file where a directory should be, or too
   little free space for the expected outputs is a one-line SettingsError (exit 2).
2. Every file is written atomically (a temporary name beside it, then os.replace): it is
   either whole or absent. The CSV rows stream to disk during the run (world/rowstream.py),
   so memory does not grow with the run's length.
3. A write that fails after the run does not lose the result: it is still printed, and each
   file that could not be written is named on stderr (exit 1).
4. An interrupted run (SIGINT, SIGTERM) writes what it has, with ``"partial": true``.
5. A run never overwrites another's results: an --out folder that holds an earlier run's
   files (RUN_FILES) is refused before the run starts (one line, exit 2), unless the command
   was told to replace them (`--overwrite`).
6. Every metrics.json records how its result was made (deploy/config.py rule 3): the config,
   the version, the plugins and the code fingerprint.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import sys
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

from dsa.protocol.errors import SettingsError
from dsa.world.metrics import ROBOT_COLUMNS, timeseries_columns
from dsa.world.rowstream import FILE_MODE, CsvStream

SUMMARY_ROWS: tuple[tuple[str, str, str], ...] = (
    ("scenario", "scenario", "{}"),
    ("behaviour", "behaviour", "{}"),
    ("robots", "robots", "{}"),
    ("arena_m", "arena [m]", "{:g}"),
    ("seed", "seed", "{}"),
    ("simulated_s", "simulated [s]", "{:.1f}"),
    ("t_message_s", "t_message [s]", "{:g}"),
    ("comms_dwell_s", "comms_dwell [s]", "{:g}"),
    ("eager", "eager", "{}"),
    ("converged_text", "converged", "{}"),
    ("t_conv_s", "t_conv [s]", "{:.2f}"),
    ("t_settle_s", "t_settle [s]", "{:.2f}"),
    ("r_error_m", "r_error final [m]", "{:.4f}"),
    ("bandwidth_bytes_per_s_per_robot", "bandwidth [B/s/robot]", "{:.1f}"),
    ("flops_per_s_per_robot", "computation [flops/s/robot]", "{:.1f}"),
    ("damping_ops_per_s_per_robot", "damping [ops/s/robot]", "{:.1f}"),
    ("proxy_after_conv_fraction", "t_proxyconv > t_conv", "{:.2f}"),
    ("s_error_mean_m", "s_error mean [m]", "{:.4f}"),
    ("shape_formation", "shape formation", "{}"),
    ("protocol_errors", "malformed packets dropped", "{}"),
    ("dead_robots", "robots lost", "{}"),
    ("zenoh_bytes_per_s_per_robot", "zenoh carried [B/s/robot]", "{:.1f}"),
    ("late_commands", "late commands", "{}"),
    ("lateness_text", "robot-ticks late or missed", "{}"),
    ("security_summary", "security", "{}"),
    ("wall_s", "wall clock [s]", "{:.2f}"),
    ("rtf", "real-time factor", "{:.1f}x"),
    ("rtf_cpu", "real-time factor per CPU s", "{:.1f}x"),
)


def converged_text(res: Mapping[str, Any]) -> str:
    """The verdict in words: whether r_error stayed below the threshold long enough."""
    thr = res.get("conv_threshold_m")
    below = f"r_error below {thr:g} m" if isinstance(thr, (int, float)) else "r_error below the threshold"
    if res.get("t_conv_s") is not None:
        return f"yes, at {res['t_conv_s']:.2f} s ({below} on enough ticks)"
    if res.get("r_error_m") is None:
        return "no: fewer than two robots ever reported, there is no shared frame"
    return f"no: {below} on too few ticks"


def lateness_text(z: Mapping[str, Any]) -> str | None:
    """Realtime: the share of robot-ticks whose command came late or not at all."""
    if z.get("clock") != "realtime":
        return None
    due = z.get("robot_ticks_due") or 0
    if not due:
        return None
    late, missed = z.get("late_commands", 0), z.get("missed_commands", 0)
    return (f"{100.0 * (late + missed) / due:.1f} % ({late} late, {missed} missed of {due}; "
            f"overrun ticks {z.get('overrun_ticks', 0)})")


def _fmt(fmt: str, v: Any) -> str:
    if v is None:
        return "never" if fmt != "{}" else "-"
    if isinstance(v, float) and not math.isfinite(v):
        return "-"
    try:
        return fmt.format(v)
    except (ValueError, TypeError):
        return str(v)


def summary_table(result: Mapping[str, Any]) -> str:
    lines = []
    res = dict(result)
    if res.get("dead"):
        res["dead_robots"] = ", ".join(f"{d['id']} at {d['t_s']:.1f} s" for d in res["dead"])
    if "t_conv_s" in res:
        res["converged_text"] = converged_text(res)
    if "r_error_m" in res and res["r_error_m"] is None:
        res["r_error_m"] = "no robots"
    if isinstance(res.get("zenoh"), Mapping):
        res["lateness_text"] = lateness_text(res["zenoh"])
    if res.get("partial"):
        lines.append(f"  {'PARTIAL RESULT':30s} {res.get('interrupted', 'interrupted')} at "
                     f"t = {res.get('simulated_s', 0.0):.1f} s")
    for key, label, fmt in SUMMARY_ROWS:
        if key == "shape_formation" and res.get(key):
            lines.append(f"  {label:30s} enrichment (in-shape fraction / the shape's area share; 1 = random) "
                         "at +0 +20 +40 s")
            lines.extend(_shape_line(o) for o in res[key])
        elif key in res and (res[key] is not None or key.startswith("t_")):
            lines.append(f"  {label:30s} {_fmt(fmt, res[key])}")
    bw = res.get("bandwidth_by_type") or {}
    for k, v in bw.items():
        if v:
            lines.append(f"    {k:28s} {v:.1f} B/s/robot")
    lines += _radio_lines(res)
    return "\n".join(lines)


def _radio_lines(res: Mapping[str, Any]) -> list[str]:
    """A radio model's drops, and with adversaries the honest robots' figures and who is named."""
    out = []
    radio = res.get("radio") or {}
    if res.get("radio_settings") or radio.get("model") == "model":
        out.append(f"  {'radio':30s} {', '.join(f'{k}={v:g}' for k, v in (res.get('radio_settings') or {}).items())}")
        sent = res.get("sent_bytes_per_s_per_robot")
        if sent is not None:
            out.append(f"  {'sent [B/s/robot]':30s} {sent:.1f}")
        drops = {k: v for k, v in (radio.get("dropped_packets_by_cause") or {}).items() if v}
        out.append(f"  {'packets dropped':30s} {res.get('packets_dropped', 0)} of {res.get('packets_sent', 0)}"
                   + (f" ({', '.join(f'{k} {v}' for k, v in drops.items())})" if drops else ""))
    honest = res.get("honest")
    if honest:
        out.append(f"  {'adversaries':30s} {', '.join(res.get('adversaries') or [])}")
        out.append(f"  {'honest t_conv [s]':30s} {_fmt('{:.2f}', honest.get('t_conv_s'))}")
        out.append(f"  {'honest r_error final [m]':30s} {_fmt('{:.4f}', honest.get('r_error_m'))}")
    named = (res.get("suspicion") or {}).get("named_final") or {}
    if named:
        out.append(f"  {'suspected at the end':30s} "
                   + "; ".join(f"robot {r} names {', '.join(map(str, v))}" for r, v in named.items()))
    return out


def _shape_line(o: Mapping[str, Any]) -> str:
    """One shape occurrence of the summary table: its enrichment (world/shape_metrics.py)."""
    head = f"{o['name']} @ {o['t_start_s']:g} s"
    if o.get("share") is None:
        return f"    {head:28s} no sample"
    ex = lambda v: "-" if v is None else f"x{v:.1f}"  # noqa: E731
    at = o.get("enrichment_at") or {}
    level = o.get("enrichment_level", 3.0)
    reached = ("not reached" if o.get("t_enriched_s") is None else f"from +{o['t_enriched_s']:.0f} s")
    tail = (f"{' '.join(ex(at.get(k)) for k in ('0', '20', '40')):18s} end {ex(o.get('enrichment_final')):6s} "
            f"x{level:g} {reached}{'' if o.get('converged_start') else ' (swarm not all converged)'}"
            f"{'' if o.get('complete') else ', cut short'}")
    return f"    {head:28s} {tail}"


def print_result(result: Mapping[str, Any], as_json: bool) -> None:
    if as_json:
        print(json.dumps(jsonable(result)))
    else:
        print(summary_table(result))
    sys.stdout.flush()


def jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        f = float(x)
        return f if math.isfinite(f) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` to ``path`` whole or not at all (temporary file, fsync, os.replace)."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.partial-", dir=path.parent)
    try:
        os.fchmod(fd, FILE_MODE)
        with os.fdopen(fd, "w", newline="") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def columns_text(columns: Mapping[str, np.ndarray]) -> str:
    names = list(columns)
    rows: Iterable = zip(*(np.asarray(columns[n]).tolist() for n in names)) if names else ()
    buf = io.StringIO(newline="")
    w = csv.writer(buf)
    w.writerow(names)
    for r in rows:
        w.writerow(["" if isinstance(v, float) and math.isnan(v) else repr(v) if isinstance(v, float) else v
                    for v in r])
    return buf.getvalue()


def write_columns(path: Path, columns: Mapping[str, np.ndarray]) -> None:
    atomic_write_text(path, columns_text(columns))


def write_outputs(out_dir: str | Path, result: Mapping[str, Any], timeseries: Mapping[str, np.ndarray],
                  robot_rows: Mapping[str, np.ndarray]) -> Path:
    """All three files from in-memory columns (each atomically)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out / "metrics.json", json.dumps(jsonable(result), indent=2) + "\n")
    write_columns(out / "timeseries.csv", timeseries)
    write_columns(out / "robots.csv", robot_rows)
    return out


def write_graphs(path: str | Path, graphs: list[dict]) -> None:
    atomic_write_text(path, json.dumps(jsonable({"robots": graphs}), indent=1) + "\n")


# --- checking output paths before a run -------------------------------------------------

ROW_BYTES = 130
"""robots.csv bytes per row (7 fields, floats as repr), a generous mean."""
TIMESERIES_ROW_BYTES = 500
RRD_BYTES_PER_ROBOT_FRAME = 400
"""Rerun recording bytes per robot per logged frame (measured ~150-250 on the default view)."""
SPARE_BYTES = 1 << 20
"""Free space kept beyond the estimate [bytes]."""


def expected_bytes(n_robots: int, duration_s: float, metrics_hz: float) -> int:
    """About how much --out writes: robots.csv, timeseries.csv and metrics.json."""
    samples = duration_s * metrics_hz + 2
    return int(samples * (n_robots * ROW_BYTES + TIMESERIES_ROW_BYTES) + 20_000 + 200 * n_robots)


def expected_rrd_bytes(n_robots: int, duration_s: float, log_rate_hz: float) -> int:
    return int(duration_s * log_rate_hz * n_robots * RRD_BYTES_PER_ROBOT_FRAME + 100_000)


def _human(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB"):
        if n < 1024 or unit == "GiB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1024
    return f"{n:.1f} GiB"


def _check_dir(d: Path, flag: str) -> None:
    """Make ``d`` (and parents) and prove it writable; SettingsError in one line otherwise."""
    try:
        d.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise SettingsError(f"{flag} {d}: a file is in the way (not a directory): choose another path") from None
    except NotADirectoryError:
        raise SettingsError(f"{flag} {d}: a parent of it is a file, not a directory: choose another path") from None
    except OSError as exc:
        raise SettingsError(f"{flag} {d}: cannot create it ({exc.strerror}): choose another path") from None
    if not d.is_dir():
        raise SettingsError(f"{flag} {d} is not a directory: choose another path")
    try:
        fd, tmp = tempfile.mkstemp(prefix=".dsa-write-check-", dir=d)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise SettingsError(f"{flag} {d}: cannot write there ({exc.strerror}): choose another path") from None


def _check_space(d: Path, need: int, flag: str) -> None:
    try:
        st = os.statvfs(d)
    except OSError:
        return
    free = st.f_bavail * st.f_frsize
    if free < need + SPARE_BYTES:
        raise SettingsError(f"{flag} {d}: only {_human(free)} free, the outputs need about "
                            f"{_human(need + SPARE_BYTES)}: free some space or choose another path")


RUN_FILES = ("metrics.json", "timeseries.csv", "robots.csv")
"""The files of a run's --out folder; any of them there means an earlier run's results (rule 5)."""


def check_earlier_run(d: str | Path, overwrite: bool, how: str = "pass --overwrite to replace them",
                      flag: str = "--out") -> None:
    """Rule 5: SettingsError in one line if ``d`` holds an earlier run's results and not ``overwrite``."""
    d = Path(d)
    if overwrite or not d.is_dir():
        return
    there = [name for name in RUN_FILES if (d / name).is_file()]
    if there:
        raise SettingsError(f"{flag} {d} holds an earlier run's results ({', '.join(there)}): choose another "
                            f"{flag}, or {how}")


def check_output_paths(*, out: str | None = None, rrd: str | Path | None = None,
                       export_graph: str | None = None, n_robots: int = 10, duration_s: float = 0.0,
                       metrics_hz: float = 10.0, log_rate_hz: float = 10.0) -> None:
    """Rule 1: fail before the run, in one line, if an output could not be written."""
    need: dict[Path, int] = {}
    if out:
        d = Path(out)
        if d.exists() and not d.is_dir():
            raise SettingsError(f"--out {d} is an existing file: give a directory")
        _check_dir(d, "--out")
        for name in ("metrics.json", "timeseries.csv", "robots.csv"):
            if (d / name).is_dir():
                raise SettingsError(f"--out {d}: {name} there is a directory: remove it or choose another --out")
        need[d.resolve()] = need.get(d.resolve(), 0) + expected_bytes(n_robots, duration_s, metrics_hz)
    for flag, path, size in (("--rrd", rrd, expected_rrd_bytes(n_robots, duration_s, log_rate_hz)),
                             ("--export-graph", export_graph, 2000 * n_robots + 10_000)):
        if not path:
            continue
        f = Path(path)
        if f.is_dir():
            raise SettingsError(f"{flag} {f} is a directory: give a file name")
        _check_dir(f.parent, flag)
        need[f.parent.resolve()] = need.get(f.parent.resolve(), 0) + size
    for d, n in need.items():
        _check_space(d, n, "--out" if out and Path(out).resolve() == d else "output directory")


class RunOutputs:
    """--out DIR of one run: rows streamed during the run, metrics.json at the end (rules 2-4).

    ``outputs = RunOutputs(dir)``; ``outputs.attach(world)`` before tick 0; after the run
    ``errors = outputs.finish(summary)``: one line per file that could not be written."""

    def __init__(self, out_dir: str | Path, settings: Any = None) -> None:
        self.dir = Path(out_dir)
        self.settings = settings
        """The run's RunSettings: metrics.json records them (rule 6) if the result does not already."""
        self.world: Any = None
        self._ts: CsvStream | None = None
        self._rows: CsvStream | None = None

    def attach(self, world: Any) -> None:
        self.world = world
        self._ts = CsvStream(self.dir / "timeseries.csv", timeseries_columns(world.params))  # + metric plugins'
        self._rows = CsvStream(self.dir / "robots.csv", ROBOT_COLUMNS, int_columns=("id", "converged"))
        world.stream(self._ts, self._rows)

    def finish(self, result: Mapping[str, Any]) -> list[str]:
        errors: list[str] = []
        if self.settings is not None:
            from dsa.config import with_provenance

            result = with_provenance(result, self.settings)
        try:
            atomic_write_text(self.dir / "metrics.json", json.dumps(jsonable(result), indent=2) + "\n")
        except OSError as exc:
            errors.append(f"could not write {self.dir / 'metrics.json'}: {exc.strerror or exc}")
        for stream in (self._ts, self._rows):
            if stream is None:
                continue
            err = stream.commit()
            if err is not None:
                errors.append(f"could not write {stream.path}: {err.strerror or err}")
        return errors

    def abort(self) -> None:
        for stream in (self._ts, self._rows):
            if stream is not None:
                stream.abort()
