"""The review as an interactive page: plotly figures in one self-contained, offline HTML file.

Needs the optional ``plotly`` package (``pip install .[review]``); the command
falls back to the SVG page of :mod:`companion.review.report` without it.
plotly.js is embedded once in the page, so it opens with no network.

Figures, for one run or several (a comparison):

* **plan view** (east right, north up): the track coloured by vehicle time,
  the reported ``LOCAL_POSITION_NED``, the area, the estimated obstacles, the
  confirmed targets, the cells the gain decisions chose, the events where the
  vehicle was when they happened and, with the mission, the replayed seen
  fraction of each column of cells with its colourbar;
* **3D view** of the same, the track coloured by depth;
* **side views**: depth over vehicle time and depth over distance travelled;
* **coverage and total uncertainty** over vehicle time (with the mission);
* **decision explanation**: each logged gain decision's per-term
  contributions (stacked, signed) and total gain over vehicle time; hovering
  a decision shows its step, chosen cell, phase and every term;
* **events** by kind over time, and the full list with severities by name.

Events (:mod:`companion.review.events`) are marked on every time axis, one
legend entry per kind (click to hide or show; camera looks and plain texts
start hidden). Spatial figures and the decision explanation are drawn per run
(side by side in a comparison); the time series are overlaid, one colour per run.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import plotly.graph_objects as go  # type: ignore[import-untyped]
from plotly.offline import get_plotlyjs  # type: ignore[import-untyped]

from companion.review.analysis import Review
from companion.review.events import KINDS, Event, events
from companion.review.report import headline_rows, thin
from companion.review.tlog import MissionLog

__all__ = ["Run", "interactive_report"]

_FONT = 15
_HEIGHT = 620
_KIND_COLOURS = {"mode": "#7f7f7f", "failsafe": "#d62728", "area exit": "#9467bd",
                 "collision": "#000000", "confirmed": "#ff9f0e", "camera": "#17becf",
                 "text": "#8c564b"}
_HIDDEN_KINDS = ("camera", "text")
_RUN_COLOURS = ("#1f5fbf", "#c03030", "#2ca02c", "#9467bd")


@dataclass(frozen=True)
class Run:
    """One reviewed mission: its name on the page, figures, log and area box (None: unknown)."""

    name: str
    review: Review
    log: MissionLog
    area: tuple[np.ndarray, np.ndarray] | None = None

    @property
    def events(self) -> list[Event]:
        return events(self.log)


def _figure(title: str, xlabel: str, ylabel: str, height: int = _HEIGHT) -> go.Figure:
    fig = go.Figure()
    fig.update_layout(title=title, height=height, font={"size": _FONT}, hovermode="closest",
                      xaxis_title=xlabel, yaxis_title=ylabel, template="plotly_white",
                      legend={"font": {"size": _FONT - 1}}, margin={"t": 60, "l": 70, "r": 30})
    return fig


def _label(runs: Sequence[Run], run: Run, what: str) -> str:
    return what if len(runs) == 1 else f"{run.name}: {what}"


def _mark_events(fig: go.Figure, runs: Sequence[Run]) -> None:
    """Every run's events as vertical marks on the figure's time axis (see the module notes)."""
    fig.update_layout(yaxis2={"overlaying": "y", "range": [0, 1], "visible": False,
                              "fixedrange": True})
    for run in runs:
        evs = run.events
        for kind in KINDS:
            these = [e for e in evs if e.kind == kind]
            if not these:
                continue
            x = [v for e in these for v in (e.time, e.time, None)]
            y = [v for _ in these for v in (0.0, 1.0, None)]
            text = [v for e in these for v in (f"t={e.time:.1f} s {e.text}",) * 2 + (None,)]
            fig.add_trace(go.Scatter(
                x=x, y=y, yaxis="y2", mode="lines+markers", hovertext=text, hoverinfo="text",
                name=_label(runs, run, f"{kind} ({len(these)})"), legendgroup=f"{run.name}:{kind}",
                line={"color": _KIND_COLOURS[kind], "width": 1.5, "dash": "dot"},
                marker={"size": 7, "symbol": "triangle-down"},
                visible="legendonly" if kind in _HIDDEN_KINDS else True))


def _at_times(r: Review, times: np.ndarray) -> np.ndarray:
    """The track interpolated at vehicle ``times`` (s): where the vehicle was."""
    if len(r.times) == 0:
        return np.zeros((len(times), 3))
    return np.stack([np.interp(times, r.times, r.track[:, i]) for i in range(3)], axis=1)


def _decision_hover(log: MissionLog, centres: np.ndarray | None) -> list[str]:
    out = []
    for n, (t, d) in enumerate(log.decisions):
        where = "" if centres is None else f" centre {np.round(centres[n], 1).tolist()} m"
        terms = "<br>".join(f"  {k}: {v:+.4f}" for k, v in d.contributions.items())
        out.append(f"decision at t={t:.1f} s, step {d.step}<br>cell {list(d.cell)}{where}<br>"
                   f"phase {d.phase}, gain {d.gain:.4f}<br>{terms}")
    return out


def _plan(run: Run) -> go.Figure:
    r, log = run.review, run.log
    fig = _figure(f"plan view: {run.name}", "east (m)", "north (m)", height=_HEIGHT + 80)
    fig.update_yaxes(scaleanchor="x", scaleratio=1)
    if run.area is not None:
        lo, hi = run.area
        if r.top_view is not None:
            ni, nj = r.top_view.shape
            fig.add_trace(go.Heatmap(
                z=r.top_view, x=np.linspace(lo[1], hi[1], 2 * nj + 1)[1::2],
                y=np.linspace(lo[0], hi[0], 2 * ni + 1)[1::2], zmin=0, zmax=1, colorscale="Blues",
                name="seen fraction", hovertemplate="east %{x:.0f} m, north %{y:.0f} m<br>"
                "seen %{z:.2f}<extra></extra>",
                colorbar={"title": {"text": "seen fraction"}, "x": 1.16, "len": 0.9}))
        fig.add_shape(type="rect", x0=lo[1], x1=hi[1], y0=lo[0], y1=hi[0],
                      line={"color": "#444", "width": 2}, name="area")
    if len(log.positions):
        k = thin(len(log.positions))
        fig.add_trace(go.Scatter(x=log.positions[k, 2], y=log.positions[k, 1], mode="lines",
                                 name="reported LOCAL_POSITION_NED", line={"color": "#bbb", "width": 1}))
    if len(r.track):
        k = thin(len(r.track))
        fig.add_trace(go.Scatter(
            x=r.track[k, 1], y=r.track[k, 0], mode="lines+markers", name="track (sonar poses)",
            line={"color": "#999", "width": 1},
            marker={"size": 4, "color": r.times[k], "colorscale": "Viridis",
                    "colorbar": {"title": {"text": "time (s)"}, "x": 1.02, "len": 0.9}},
            customdata=np.stack([r.times[k], r.track[k, 2]], axis=1),
            hovertemplate="t=%{customdata[0]:.0f} s<br>N %{y:.1f} E %{x:.1f} D %{customdata[1]:.1f}"
                          "<extra>track</extra>"))
        fig.add_trace(go.Scatter(x=[r.track[0, 1]], y=[r.track[0, 0]], mode="markers", name="start",
                                 marker={"size": 12, "color": "black", "symbol": "square"}))
    for s in r.obstacles:
        fig.add_shape(type="circle", x0=s[1] - s[3], x1=s[1] + s[3], y0=s[0] - s[3], y1=s[0] + s[3],
                      fillcolor="rgba(90,90,90,0.45)", line={"color": "#555"})
    if len(r.obstacles):
        fig.add_trace(go.Scatter(
            x=r.obstacles[:, 1], y=r.obstacles[:, 0], mode="markers", name="obstacles (estimated)",
            marker={"size": 6, "color": "#555"}, customdata=r.obstacles[:, 2:4],
            hovertemplate="obstacle N %{y:.1f} E %{x:.1f} D %{customdata[0]:.1f}, "
                          "r %{customdata[1]:.1f} m<extra></extra>"))
    if r.confirmed:
        pts = np.array([p for _, p in r.confirmed])
        fig.add_trace(go.Scatter(
            x=pts[:, 1], y=pts[:, 0], mode="markers", name=f"confirmed targets ({len(pts)})",
            marker={"size": 16, "color": "#ff9f0e", "symbol": "star", "line": {"width": 1}},
            hovertext=[f"confirmed at t={t:.0f} s: {np.round(p, 1).tolist()}" for t, p in r.confirmed],
            hoverinfo="text"))
    if r.decision_centres is not None and len(r.decision_centres):
        c = r.decision_centres
        fig.add_trace(go.Scatter(x=c[:, 1], y=c[:, 0], mode="markers", name="chosen cells (decisions)",
                                 marker={"size": 9, "symbol": "x", "color": "#e377c2"},
                                 hovertext=_decision_hover(log, c), hoverinfo="text"))
    marked = [e for e in run.events if e.kind not in _HIDDEN_KINDS]
    if marked:
        at = _at_times(r, np.array([e.time for e in marked]))
        fig.add_trace(go.Scatter(
            x=at[:, 1], y=at[:, 0], mode="markers", name="events where they happened",
            marker={"size": 10, "symbol": "diamond", "color": [_KIND_COLOURS[e.kind] for e in marked],
                    "line": {"width": 1, "color": "white"}},
            hovertext=[f"t={e.time:.1f} s {e.kind}: {e.text}" for e in marked], hoverinfo="text"))
    fig.update_layout(legend={"orientation": "h", "y": -0.12})
    return fig


def _sphere(c: np.ndarray, radius: float, n: int = 10) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    u, v = np.meshgrid(np.linspace(0, 2 * np.pi, 2 * n), np.linspace(0, np.pi, n))
    return (c[0] + radius * (np.cos(u) * np.sin(v)).ravel(), c[1] + radius * (np.sin(u) * np.sin(v)).ravel(),
            c[2] + radius * np.cos(v).ravel())


def _three_d(run: Run) -> go.Figure:
    r = run.review
    fig = _figure(f"3D view: {run.name} (depth down)", "", "", height=_HEIGHT + 80)
    if len(r.track):
        k = thin(len(r.track))
        fig.add_trace(go.Scatter3d(
            x=r.track[k, 1], y=r.track[k, 0], z=r.track[k, 2], mode="lines+markers", name="track",
            line={"width": 2, "color": "#999"},
            marker={"size": 3, "color": r.track[k, 2], "colorscale": "Viridis",
                    "colorbar": {"title": {"text": "depth (m)"}}},
            customdata=r.times[k],
            hovertemplate="t=%{customdata:.0f} s<br>N %{y:.1f} E %{x:.1f} D %{z:.1f}<extra></extra>"))
    for n, s in enumerate(r.obstacles):
        x, y, z = _sphere(s[[1, 0, 2]], float(s[3]))
        fig.add_trace(go.Mesh3d(x=x, y=y, z=z, alphahull=0, color="#666", opacity=0.35,
                                name="obstacles (estimated)", legendgroup="obstacles",
                                showlegend=n == 0, hoverinfo="name"))
    if r.confirmed:
        pts = np.array([p for _, p in r.confirmed])
        fig.add_trace(go.Scatter3d(x=pts[:, 1], y=pts[:, 0], z=pts[:, 2], mode="markers",
                                   name="confirmed targets",
                                   marker={"size": 6, "color": "#ff9f0e", "symbol": "diamond"}))
    if r.decision_centres is not None and len(r.decision_centres):
        c = r.decision_centres
        fig.add_trace(go.Scatter3d(x=c[:, 1], y=c[:, 0], z=c[:, 2], mode="markers",
                                   name="chosen cells", marker={"size": 3, "color": "#e377c2"},
                                   hovertext=_decision_hover(run.log, c), hoverinfo="text"))
    scene: dict = {"xaxis_title": "east (m)", "yaxis_title": "north (m)",
                   "zaxis": {"title": {"text": "down (m)"}, "autorange": "reversed"},
                   "aspectmode": "data"}
    if run.area is not None:
        lo, hi = run.area
        scene.update(xaxis_range=[lo[1], hi[1]], yaxis_range=[lo[0], hi[0]])
        scene["zaxis"]["range"] = [hi[2], lo[2]]
        scene["zaxis"].pop("autorange")
    fig.update_layout(scene=scene, legend={"orientation": "h", "y": -0.05})
    return fig


def _depth_time(runs: Sequence[Run]) -> go.Figure:
    fig = _figure("side view: depth over time (events marked)", "vehicle time (s)", "depth (m, down)")
    fig.update_yaxes(autorange="reversed")
    for run, colour in zip(runs, _RUN_COLOURS, strict=False):
        r = run.review
        k = thin(len(r.track))
        fig.add_trace(go.Scatter(x=r.times[k], y=r.track[k, 2], mode="lines",
                                 name=_label(runs, run, "depth"), line={"color": colour, "width": 2}))
    _mark_events(fig, runs)
    return fig


def _depth_distance(runs: Sequence[Run]) -> go.Figure:
    fig = _figure("side view: depth over distance travelled", "distance travelled (m)", "depth (m, down)")
    fig.update_yaxes(autorange="reversed")
    for run, colour in zip(runs, _RUN_COLOURS, strict=False):
        r = run.review
        along = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(r.track, axis=0), axis=1))])
        k = thin(len(r.track))
        fig.add_trace(go.Scatter(x=along[k], y=r.track[k, 2], mode="lines", customdata=r.times[k],
                                 name=_label(runs, run, "depth"), line={"color": colour, "width": 2},
                                 hovertemplate="%{x:.0f} m, depth %{y:.1f} m, t=%{customdata:.0f} s"))
    return fig


def _coverage(runs: Sequence[Run]) -> go.Figure | None:
    with_curve = [run for run in runs if run.review.curve and len(run.review.times)]
    if not with_curve:
        return None
    fig = _figure("coverage and total uncertainty (replayed) over time", "vehicle time (s)", "%")
    for run, colour in zip(runs, _RUN_COLOURS, strict=False):
        if run not in with_curve:
            continue
        r = run.review
        c = np.array(r.curve, dtype=float)
        t = r.times[np.clip(c[:, 0].astype(int) - 1, 0, len(r.times) - 1)]
        top = float(c[:, 2].max()) or 1.0
        fig.add_trace(go.Scatter(x=t, y=100 * c[:, 1], mode="lines+markers", line={"color": colour},
                                 name=_label(runs, run, "coverage (%)")))
        fig.add_trace(go.Scatter(x=t, y=100 * c[:, 2] / top, mode="lines+markers",
                                 line={"color": colour, "dash": "dash"}, customdata=c[:, 2],
                                 name=_label(runs, run, "total uncertainty (% of start)"),
                                 hovertemplate="%{y:.1f} % (%{customdata:.1f})"))
    _mark_events(fig, with_curve)
    return fig


def _decisions(run: Run) -> go.Figure | None:
    log = run.log
    if not log.decisions:
        return None
    fig = _figure(f"decision explanation: {run.name} (each term's weighted contribution to the gain)",
                  "vehicle time (s)", "contribution to the gain")
    t = np.array([tt for tt, _ in log.decisions])
    names = list(dict.fromkeys(k for _, d in log.decisions for k in d.contributions))
    for name in names:
        fig.add_trace(go.Bar(x=t, y=[d.contributions.get(name, 0.0) for _, d in log.decisions],
                             name=name, hovertemplate=f"{name}: %{{y:+.4f}}<extra></extra>"))
    fig.add_trace(go.Scatter(x=t, y=[d.gain for _, d in log.decisions], mode="lines+markers",
                             name="total gain", line={"color": "black", "width": 2},
                             marker={"size": 8}, hovertext=_decision_hover(log, run.review.decision_centres),
                             hoverinfo="text"))
    fig.update_layout(barmode="relative", bargap=0.0)
    _mark_events(fig, [run])
    return fig


def _timeline(runs: Sequence[Run]) -> go.Figure:
    fig = _figure("events by kind", "vehicle time (s)", "", height=380)
    for run, colour in zip(runs, _RUN_COLOURS, strict=False):
        evs = run.events
        fig.add_trace(go.Scatter(
            x=[e.time for e in evs], y=[_label(runs, run, e.kind) for e in evs], mode="markers",
            name=run.name, marker={"size": 11, "color": [_KIND_COLOURS[e.kind] for e in evs],
                                   "line": {"width": 1.5, "color": colour}},
            hovertext=[f"t={e.time:.1f} s {e.text}" for e in evs], hoverinfo="text"))
    return fig


_CSS = """
body { font-family: sans-serif; margin: 24px; color: #222; font-size: 16px; }
table { border-collapse: collapse; margin-bottom: 16px; }
td, th { padding: 4px 12px; border-bottom: 1px solid #ddd; text-align: left; vertical-align: top; }
.row { display: grid; grid-template-columns: repeat(var(--cols), minmax(0, 1fr)); gap: 12px; }
.events { max-height: 480px; overflow-y: auto; display: block; }
"""


def _div(fig: go.Figure) -> str:
    return fig.to_html(full_html=False, include_plotlyjs=False,
                       config={"displaylogo": False, "responsive": True})


def _row(figs: Sequence[go.Figure | None]) -> str:
    present = [f for f in figs if f is not None]
    if not present:
        return ""
    return (f'<div class="row" style="--cols: {len(figs)}">'
            + "".join("<div></div>" if f is None else f"<div>{_div(f)}</div>" for f in figs) + "</div>")


def _headline(runs: Sequence[Run]) -> str:
    tables = [dict(headline_rows(run.review, run.log)) for run in runs]
    keys = list(dict.fromkeys(k for t in tables for k in t))
    head = "".join(f"<th>{html.escape(run.name)}</th>" for run in runs)
    body = "\n".join("<tr><td>" + html.escape(k) + "</td>"
                     + "".join(f"<td>{html.escape(t.get(k, '-'))}</td>" for t in tables) + "</tr>"
                     for k in keys)
    return f"<table><tr><th></th>{head}</tr>\n{body}</table>"


def _event_list(runs: Sequence[Run]) -> str:
    rows = sorted(((e, run.name) for run in runs for e in run.events), key=lambda x: x[0].time)
    who = len(runs) > 1
    body = "\n".join(f"<tr><td>{e.time:.1f}</td>" + (f"<td>{html.escape(name)}</td>" if who else "")
                     + f"<td>{html.escape(e.kind)}</td><td>{html.escape(e.text)}</td></tr>"
                     for e, name in rows)
    head = "<th>time (s)</th>" + ("<th>run</th>" if who else "") + "<th>kind</th><th>event</th>"
    return f'<table class="events"><tr>{head}</tr>\n{body}</table>'


def interactive_report(runs: Sequence[Run], title: str = "") -> str:
    """The interactive page of ``runs`` (one run, or several compared); one HTML string."""
    if not runs:
        raise ValueError("nothing to review: no run given")
    name = html.escape(title or " vs ".join(run.name for run in runs))
    sections = [
        ("Plan view", _row([_plan(run) for run in runs])),
        ("3D view", _row([_three_d(run) for run in runs])),
        ("Side views", _row([_depth_time(runs)]) + _row([_depth_distance(runs)])),
        ("Coverage and uncertainty", _row([_coverage(runs)])),
        ("Decision explanation", _row([_decisions(run) for run in runs])
         or "<p>No gain decision in the log (AUV_DECISION).</p>"),
        ("Events", _row([_timeline(runs)]) + _event_list(runs)),
    ]
    body = "\n".join(f"<h2>{html.escape(h)}</h2>\n{s}" for h, s in sections if s)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>Mission review: {name}</title>
<style>{_CSS}</style>
<script type="text/javascript">{get_plotlyjs()}</script></head>
<body>
<h1>Mission review</h1>
<p>{name}</p>
{_headline(runs)}
<p>Hover for values; click a legend entry to hide or show it; drag to zoom, double-click to reset.
Events are marked on every time axis (camera looks and plain status texts start hidden).</p>
{body}
</body></html>
"""
