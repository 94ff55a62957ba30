"""The review as text (terminal) and as one self-contained HTML page with SVG plots.

The page needs no network and no plotting library: the plots are inline SVG
drawn here (the interactive page, when plotly is installed, is
:mod:`companion.review.interactive`). Plots: the plan view (east to the right,
north up) with the area, the track, the estimated obstacles, the confirmed
targets and, with the mission, the replayed fraction of each column of cells
the sonar has seen (mean over depth); depth over time with the events marked
(:mod:`companion.review.events`); coverage and total uncertainty over scans.
"""

from __future__ import annotations

import html
from collections.abc import Sequence

import numpy as np

from companion.review.analysis import Review
from companion.review.events import Event, events, kind_counts
from companion.review.tlog import MissionLog

__all__ = ["text_report", "compare_text", "html_report", "headline_rows", "thin"]

_MAX_POINTS = 4000  # polyline points per plot; longer tracks are thinned evenly


def _fmt(x: float | None, unit: str = "", nd: int = 1) -> str:
    return "-" if x is None else f"{x:.{nd}f}{unit}"


def thin(n: int, limit: int = _MAX_POINTS) -> np.ndarray:
    """Indices of at most ``limit`` of ``n`` points, evenly spread, first and last kept."""
    return np.unique(np.linspace(0, n - 1, min(n, limit)).astype(int)) if n else np.zeros(0, int)


def headline_rows(r: Review, log: MissionLog) -> list[tuple[str, str]]:
    """The headline figures as (label, value) rows, the same in the terminal and on the pages."""
    rows = [
        ("vehicle", f"{log.vehicle or 'unknown'} (system {log.sysid})"),
        ("scans", f"{r.scans} ({r.incomplete_scans} incomplete, {r.lost_scans} lost)"),
        ("setpoints", str(r.setpoints)),
        ("duration", _fmt(r.duration, " s")),
        ("path", _fmt(r.path_length, " m")),
        ("max speed", _fmt(r.max_speed, " m/s", 2)
         + ("" if r.max_speed_limit is None else f" (limit {r.max_speed_limit:g})")),
        ("targets confirmed", str(len(r.confirmed))),
        ("camera looks: confirmed / nothing / out of range / unanswered",
         f"{len(r.confirmed)} / {r.looks_nothing} / {r.looks_out_of_range} / {r.looks_unanswered}"),
        ("sonar contacts: target / obstacle", f"{r.target_contacts} / {r.obstacle_contacts}"),
        ("obstacles estimated", str(len(r.obstacles))),
        ("min clearance to an estimated obstacle", _fmt(r.min_clearance, " m")
         + ("" if r.safety_margin is None else f" (safety margin {r.safety_margin:g})")),
        ("setpoint miss: median / max", f"{_fmt(r.setpoint_miss_median, ' m', 2)} / "
                                        f"{_fmt(r.setpoint_miss_max, ' m', 2)}"),
    ]
    said = kind_counts(events(log))
    rows.append(("reported: failsafes / area exits / collisions",
                 f"{said['failsafe']} / {said['area exit']} / {said['collision']}"))
    rows.append(("gain decisions logged", str(len(log.decisions))
                 + (f" ({log.dropped['AUV_DECISION']} malformed, dropped)"
                    if log.dropped["AUV_DECISION"] else "")))
    if r.area_exits is not None:
        rows.append(("scans outside the area", str(r.area_exits)))
    if r.turn_violations is not None:
        rows.append(("moves breaking the turn limits (Eq. 29-32)", str(r.turn_violations)))
    if r.curve:
        _, cov, unc = r.curve[-1]
        rows.append(("coverage (replayed)", f"{100 * cov:.1f} %"))
        rows.append(("total uncertainty (replayed, Eq. 18)", f"{unc:.1f}"))
    return rows


def text_report(r: Review, log: MissionLog) -> str:
    """The headline figures and the event list, for a terminal."""
    rows = headline_rows(r, log)
    w = max(len(k) for k, _ in rows)
    lines = [f"review of {log.path}"] + [f"  {k:<{w}}  {v}" for k, v in rows]
    for t, p in r.confirmed:
        lines.append(f"  confirmed at t={t:.0f} s: {np.round(p, 1).tolist()}")
    return "\n".join(lines)


def compare_text(runs: Sequence[tuple[str, Review, MissionLog]]) -> str:
    """The headline figures of several runs side by side, one column per run."""
    tables = [dict(headline_rows(r, log)) for _, r, log in runs]
    keys = list(dict.fromkeys(k for t in tables for k in t))
    heads = [name for name, _, _ in runs]
    cols = [[h, *(t.get(k, "-") for k in keys)] for h, t in zip(heads, tables, strict=True)]
    widths = [max(len(c) for c in col) for col in cols]
    w = max(len(k) for k in keys)
    lines = []
    for i, key in enumerate(["", *keys]):
        cells = (f"{col[i]:<{cw}}" for col, cw in zip(cols, widths, strict=True))
        lines.append(f"  {key:<{w}}  " + "  ".join(cells))
    return "\n".join(lines)


def _ticks(lo: float, hi: float, n: int = 5) -> np.ndarray:
    """About ``n`` round tick values (steps of 1, 2 or 5 times a power of ten) within [lo, hi]."""
    raw = (hi - lo) / max(n - 1, 1)
    mag = 10.0 ** np.floor(np.log10(raw))
    step = mag * min((m for m in (1.0, 2.0, 5.0, 10.0) if m * mag >= raw), default=10.0)
    return np.arange(np.ceil(lo / step) * step, hi + 1e-9 * step, step)


class _Plot:
    """An SVG plot of data box ``(x0, x1) x (y0, y1)`` with ticked axes."""

    W, H, PAD = 520, 360, 48

    def __init__(self, title: str, x: tuple[float, float], y: tuple[float, float],
                 xlabel: str, ylabel: str, *, equal: bool = False, flip_y: bool = False) -> None:
        self.x0, self.x1 = x if x[1] > x[0] else (x[0], x[0] + 1.0)
        self.y0, self.y1 = y if y[1] > y[0] else (y[0], y[0] + 1.0)
        self.flip_y = flip_y
        self.w: float = self.W - 2 * self.PAD
        self.h: float = self.H - 2 * self.PAD
        if equal:
            s = min(self.w / (self.x1 - self.x0), self.h / (self.y1 - self.y0))
            self.w, self.h = s * (self.x1 - self.x0), s * (self.y1 - self.y0)
        head = f'<text x="{self.W / 2}" y="18" text-anchor="middle" class="t">{html.escape(title)}</text>'
        self.parts = [head]
        self._axes(xlabel, ylabel)

    def px(self, x: np.ndarray | float, y: np.ndarray | float) -> tuple:
        u = self.PAD + (np.asarray(x, dtype=float) - self.x0) / (self.x1 - self.x0) * self.w
        f = (np.asarray(y, dtype=float) - self.y0) / (self.y1 - self.y0)
        v = self.PAD + (f if self.flip_y else 1.0 - f) * self.h
        return u, v

    def _axes(self, xlabel: str, ylabel: str) -> None:
        P = self.PAD
        self.parts.append(f'<rect x="{P}" y="{P}" width="{self.w:.1f}" height="{self.h:.1f}" class="ax"/>')
        for xt in _ticks(self.x0, self.x1):
            u, _ = self.px(xt, self.y0)
            self.parts.append(f'<text x="{u:.1f}" y="{P + self.h + 16:.1f}" '
                              f'text-anchor="middle">{xt:g}</text>')
        for yt in _ticks(self.y0, self.y1):
            _, v = self.px(self.x0, yt)
            self.parts.append(f'<text x="{P - 4}" y="{v + 4:.1f}" text-anchor="end">{yt:g}</text>')
        self.parts.append(f'<text x="{P + self.w / 2:.1f}" y="{P + self.h + 34:.1f}" '
                          f'text-anchor="middle">{html.escape(xlabel)}</text>')
        self.parts.append(f'<text x="12" y="{P + self.h / 2:.1f}" text-anchor="middle" '
                          f'transform="rotate(-90 12 {P + self.h / 2:.1f})">{html.escape(ylabel)}</text>')

    def line(self, x: np.ndarray, y: np.ndarray, cls: str) -> None:
        if len(x) == 0:
            return
        keep = thin(len(x))
        u, v = self.px(np.asarray(x)[keep], np.asarray(y)[keep])
        pts = " ".join(f"{a:.1f},{b:.1f}" for a, b in zip(u, v, strict=True))
        self.parts.append(f'<polyline points="{pts}" class="{cls}"/>')

    def vline(self, x: float, cls: str, title: str) -> None:
        """A vertical mark across the plot at data ``x`` (an event), its text on hover."""
        u, _ = self.px(x, self.y0)
        self.parts.append(f'<line x1="{u:.1f}" x2="{u:.1f}" y1="{self.PAD}" y2="{self.PAD + self.h:.1f}" '
                          f'class="ev {cls}"><title>{html.escape(title)}</title></line>')

    def circle(self, x: float, y: float, r_data: float | None, cls: str, title: str, r_px: float = 4) -> None:
        u, v = self.px(x, y)
        r = r_px if r_data is None else max(r_data / (self.x1 - self.x0) * self.w, 1.5)
        self.parts.append(f'<circle cx="{u:.1f}" cy="{v:.1f}" r="{r:.1f}" class="{cls}">'
                          f'<title>{html.escape(title)}</title></circle>')

    def cells(self, values: np.ndarray, x: tuple[float, float], y: tuple[float, float]) -> None:
        """A heat map of ``values[i, j]`` (0..1) over x (axis 1) and y (axis 0) ranges, under the axes."""
        ny, nx = values.shape
        rects = []
        xs, ys = np.linspace(*x, nx + 1), np.linspace(*y, ny + 1)
        for i in range(ny):
            for j in range(nx):
                u0, v0 = self.px(xs[j], ys[i + 1])
                u1, v1 = self.px(xs[j + 1], ys[i])
                a = float(np.clip(values[i, j], 0.0, 1.0))
                rects.append(f'<rect x="{min(u0, u1):.1f}" y="{min(v0, v1):.1f}" '
                             f'width="{abs(u1 - u0):.1f}" height="{abs(v1 - v0):.1f}" '
                             f'fill="rgb({int(255 - 150 * a)},{int(255 - 90 * a)},255)"/>')
        self.parts[1:1] = rects

    def svg(self) -> str:
        body = "\n".join(self.parts)
        return f'<svg xmlns="http://www.w3.org/2000/svg" width="{self.W}" height="{self.H}">\n{body}\n</svg>'


def _plan_view(r: Review, log: MissionLog, area: tuple[np.ndarray, np.ndarray] | None) -> str:
    tr = r.track
    if area is not None:
        lo, hi = area
    elif len(tr):
        lo, hi = tr.min(axis=0), tr.max(axis=0)
    else:
        lo, hi = np.zeros(3), np.ones(3)
    p = _Plot("plan view (east right, north up)", (lo[1], hi[1]), (lo[0], hi[0]), "east (m)",
              "north (m)", equal=True)
    if r.top_view is not None and area is not None:
        p.cells(r.top_view, (lo[1], hi[1]), (lo[0], hi[0]))
    if len(log.positions):
        p.line(log.positions[:, 2], log.positions[:, 1], "rep")
    p.line(tr[:, 1], tr[:, 0], "trk")
    for s in r.obstacles:
        p.circle(s[1], s[0], s[3], "obs", f"obstacle r={s[3]:.1f} m at {np.round(s[:3], 1).tolist()}")
    for t, q in r.confirmed:
        p.circle(q[1], q[0], None, "tgt", f"target confirmed at t={t:.0f} s: {np.round(q, 1).tolist()}")
    if len(tr):
        p.circle(tr[0, 1], tr[0, 0], None, "start", "start", 5)
    return p.svg()


def _depth(r: Review, evs: list[Event]) -> str:
    z = r.track[:, 2] if len(r.track) else np.zeros(1)
    t = r.times if len(r.times) else np.zeros(1)
    p = _Plot("depth over time (events marked)", (float(t.min()), float(t.max())),
              (float(z.min()), float(z.max())), "vehicle time (s)", "depth (m, down)", flip_y=True)
    for e in evs:
        if e.kind not in ("text", "camera") and p.x0 <= e.time <= p.x1:
            p.vline(e.time, e.kind.replace(" ", "-"), f"t={e.time:.1f} s {e.kind}: {e.text}")
    p.line(r.times, r.track[:, 2], "trk")
    return p.svg()


def _curves(curve: Sequence[tuple[int, float, float]]) -> str:
    c = np.array(curve, dtype=float)
    top = float(c[:, 2].max()) or 1.0
    p = _Plot("coverage (%) and total uncertainty (% of start)", (0.0, float(c[-1, 0])), (0.0, 100.0),
              "scans", "%")
    p.line(c[:, 0], 100.0 * c[:, 1], "cov")
    p.line(c[:, 0], 100.0 * c[:, 2] / top, "unc")
    return p.svg()


_CSS = """
body { font-family: sans-serif; margin: 24px; color: #222; }
table { border-collapse: collapse; } td { padding: 2px 10px; border-bottom: 1px solid #ddd; }
svg { margin: 8px; } svg text { font-size: 13px; } svg text.t { font-size: 15px; font-weight: bold; }
.ev { stroke-width: 1.5; } .mode { stroke: #888; } .failsafe { stroke: #d00; } .area-exit { stroke: #a0f; }
.collision { stroke: #000; } .confirmed { stroke: #e8a000; }
.ax { fill: none; stroke: #444; } .trk { fill: none; stroke: #1f5fbf; stroke-width: 1.2; }
.rep { fill: none; stroke: #bbb; stroke-width: 0.8; } .cov { fill: none; stroke: #1f9f3f; stroke-width: 1.5; }
.unc { fill: none; stroke: #c03030; stroke-width: 1.5; stroke-dasharray: 5 3; }
.obs { fill: #777; fill-opacity: 0.6; } .tgt { fill: #e8a000; stroke: #000; } .start { fill: #000; }
"""


def html_report(r: Review, log: MissionLog, area: tuple[np.ndarray, np.ndarray] | None = None,
                title: str = "") -> str:
    """One self-contained HTML page: headline table, plots, events."""
    rows = "\n".join(f"<tr><td>{html.escape(k)}</td><td>{html.escape(v)}</td></tr>"
                     for k, v in headline_rows(r, log))
    evs = events(log)
    plots = [_plan_view(r, log, area), _depth(r, evs)]
    if r.curve:
        plots.append(_curves(r.curve))
    listed = "\n".join(f"<tr><td>{e.time:.1f}</td><td>{html.escape(e.kind)}</td>"
                       f"<td>{html.escape(e.text)}</td></tr>" for e in evs)
    name = html.escape(title or str(log.path))
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Mission review: {name}</title>
<style>{_CSS}</style></head>
<body>
<h1>Mission review</h1>
<p>{name}</p>
<table>{rows}</table>
<h2>Plots</h2>
<p>Plan view: blue = track (sonar poses), grey = reported LOCAL_POSITION_NED, grey discs =
obstacles estimated from the sonar, orange = confirmed targets, shading = replayed fraction
of each column of cells the sonar has seen (mean over depth, white = unseen).
Depth: events marked (grey = mode change, red = failsafe, violet = area exit, black = collision,
orange = confirmation; hover for the text). Curves: green = coverage, red dashed = total uncertainty.</p>
<div>{"".join(plots)}</div>
<h2>Events</h2>
<table><tr><td><b>time (s)</b></td><td><b>kind</b></td><td><b>event</b></td></tr>
{listed}
</table>
</body></html>
"""
