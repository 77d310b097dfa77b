"""Interactive 3D views for the notebooks (Plotly): turn the scene around in JupyterLab.

Each function takes the data it draws and returns a ``plotly.graph_objects.Figure``; a
notebook cell shows it inline. The main job's static PNGs come from :mod:`iiir.figures`, so
nothing here needs a browser to regenerate the figures.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import plotly.graph_objects as go

from iiir.frames import apply_transform


def _extent(fig: go.Figure) -> np.ndarray:
    """The x, y, z extents of everything drawn (mm)."""
    lo, hi = np.full(3, np.inf), np.full(3, -np.inf)
    for tr in fig.data:
        xyz = [np.asarray(getattr(tr, a), dtype=float) for a in "xyz"]
        if any(v.size == 0 for v in xyz):
            continue
        for k, v in enumerate(xyz):
            lo[k], hi[k] = min(lo[k], np.nanmin(v)), max(hi[k], np.nanmax(v))
    return np.where(np.isfinite(hi - lo), hi - lo, 0.0)


def _layout(fig: go.Figure, title: str, min_aspect: float = 0.25) -> go.Figure:
    """True proportions where the scene is compact; where one axis is far longer than
    another (a path along the belt), the short axes are drawn at ``min_aspect`` of the
    longest so that the scene stays legible, and the title says so."""
    ext = _extent(fig)
    ratio = ext / max(ext.max(), 1e-9)
    scene = {"xaxis_title": "x (mm)", "yaxis_title": "y (mm)", "zaxis_title": "z (mm)"}
    if ratio.min() >= min_aspect:
        scene["aspectmode"] = "data"
    else:
        r = np.maximum(ratio, min_aspect)
        scene["aspectmode"] = "manual"
        scene["aspectratio"] = dict(zip("xyz", (r / r.max()).tolist(), strict=True))
        title = f"{title} (short axes stretched)"
    fig.update_layout(
        title=title,
        scene=scene,
        height=560,
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
        legend={"itemsizing": "constant", "x": 0.0, "y": 1.0},
    )
    return fig


def _xyz(p) -> dict[str, np.ndarray]:
    """Plotly's x, y, z of (N, 3) points."""
    p = np.asarray(p, float)
    return {"x": p[:, 0], "y": p[:, 1], "z": p[:, 2]}


def _points(p: np.ndarray, name: str, color: str, size: float = 1.5, every: int = 1):
    p = np.asarray(p)[::every]
    return go.Scatter3d(
        **_xyz(p),
        mode="markers",
        name=name,
        marker={"size": size, "color": color},
    )


def _line(a, b, name: str, color: str, width: float = 5) -> go.Scatter3d:
    p = np.array([a, b], float)
    return go.Scatter3d(
        **_xyz(p),
        mode="lines",
        name=name,
        line={"color": color, "width": width},
    )


def _mesh(V: np.ndarray, F: np.ndarray, name: str, color: str, opacity: float = 0.45):
    return go.Mesh3d(
        **_xyz(V),
        i=F[:, 0],
        j=F[:, 1],
        k=F[:, 2],
        name=name,
        color=color,
        opacity=opacity,
        showlegend=True,
    )


def registration_view(
    scan_points,
    model_vertices,
    model_triangles,
    model2scanner,
    target,
    normal,
    camera,
    title: str = "The scan and the registered model",
) -> go.Figure:
    """The scan (S), the CAD model at its registered pose, the target, its normal and the
    camera that looks at it along the normal."""
    pts = np.asarray(scan_points)
    V = apply_transform(np.asarray(model2scanner), np.asarray(model_vertices))
    fig = go.Figure(
        [
            _points(pts, "scan", "#1f77b4", 1.2, max(1, len(pts) // 6000)),
            _mesh(V, np.asarray(model_triangles), "registered model", "#999999"),
            _points(np.asarray(target)[None], "target P't (Eq. (7))", "#d62728", 5),
            _line(target, np.asarray(target) + 40 * np.asarray(normal), "normal", "#d62728"),
            _points(np.asarray(camera)[None], "camera", "#2ca02c", 6),
            _line(target, camera, "line of sight", "#2ca02c", 2),
        ]
    )
    return _layout(fig, title)


def camera_path_view(
    camera_positions,
    times_s,
    target_path=None,
    window=None,
    title: str = "The camera following the part",
) -> go.Figure:
    """The camera's positions along the belt (coloured by time), the target's path, and the
    time window's ends."""
    c = np.asarray(camera_positions)
    t = np.asarray(times_s)
    traces = [
        go.Scatter3d(
            **_xyz(c),
            mode="lines+markers",
            name="camera (R)",
            marker={"size": 3, "color": t, "colorscale": "Viridis", "colorbar": {"title": "t (s)"}},
            line={"color": "#2ca02c", "width": 3},
        )
    ]
    if target_path is not None:
        p = np.asarray(target_path)
        traces.append(
            go.Scatter3d(
                **_xyz(p),
                mode="lines",
                name="target on the belt",
                line={"color": "#d62728"},
            )
        )
    if window is not None:
        for k, (label, pos) in enumerate(window):
            traces.append(_points(np.asarray(pos)[None], label, ("#ff7f0e", "#9467bd")[k % 2], 6))
    return _layout(go.Figure(traces), title)


def pick_cell_view(
    belt_y: float,
    belt_z: float,
    cameras: dict[str, np.ndarray],
    reach_mm: float,
    parts: Sequence[np.ndarray] = (),
    picks=None,
    title: str = "Kwon's pick cell",
) -> go.Figure:
    """The belt, the cameras, the SCARA's reach, part boxes and the picks' cup positions."""
    x = np.array([-200.0, 200.0])
    belt = np.array(
        [
            [x[0], belt_y - 60, belt_z],
            [x[1], belt_y - 60, belt_z],
            [x[1], belt_y + 60, belt_z],
            [x[0], belt_y + 60, belt_z],
        ]
    )
    traces = [_mesh(belt, np.array([[0, 1, 2], [0, 2, 3]]), "belt", "#444444", 0.3)]
    a = np.linspace(-np.pi / 2, np.pi / 2, 60)
    traces.append(
        go.Scatter3d(
            x=reach_mm * np.sin(a),
            y=reach_mm * np.cos(a),
            z=np.full_like(a, belt_z),
            mode="lines",
            name="SCARA reach",
            line={"color": "#ff7f0e"},
        )
    )
    traces.append(_points(np.zeros((1, 3)), "SCARA base", "#ff7f0e", 6))
    for name, c in cameras.items():
        traces.append(_points(np.asarray(c)[None], name, "#2ca02c", 6))
    for k, corners in enumerate(parts):
        hull = np.asarray(corners)
        faces = np.array(
            [
                [0, 1, 2],
                [0, 2, 3],
                [4, 5, 6],
                [4, 6, 7],
                [0, 1, 5],
                [0, 5, 4],
                [1, 2, 6],
                [1, 6, 5],
                [2, 3, 7],
                [2, 7, 6],
                [3, 0, 4],
                [3, 4, 7],
            ]
        )
        traces.append(_mesh(hull, faces, f"part {k + 1}", "#1f77b4", 0.6))
    if picks is not None:
        traces.append(_points(np.asarray(picks), "cup at the pick", "#d62728", 4))
    return _layout(go.Figure(traces), title)


def plant_view(stations: Sequence[dict], title: str = "The supervised plant") -> go.Figure:
    """The stations (coloured by their last state) around the supervisor, with the number of
    part steps each ran: a plan of the network, not a 3D scene. Hover for the details."""
    colors = {
        "idle": "#2ca02c",
        "busy": "#1f77b4",
        "lost": "#d62728",
        "stalled": "#ff7f0e",
        "detached": "#7f7f7f",
        "fault": "#d62728",
        "down": "#7f7f7f",
    }
    n = len(stations)
    ang = np.pi / 2 - 2 * np.pi * np.arange(n) / max(n, 1)
    pos = np.column_stack([np.cos(ang), np.sin(ang)])
    fig = go.Figure(
        go.Scatter(
            x=[0.0],
            y=[0.0],
            mode="markers+text",
            name="supervisor",
            text=["supervisor"],
            textposition="bottom center",
            marker={"size": 16, "color": "#000000"},
        )
    )
    for s, p in zip(stations, pos, strict=True):
        fig.add_trace(
            go.Scatter(
                x=[0.0, p[0]],
                y=[0.0, p[1]],
                mode="lines",
                line={"color": "#bbbbbb"},
                showlegend=False,
                hoverinfo="skip",
            )
        )
        fig.add_trace(
            go.Scatter(
                x=[p[0]],
                y=[p[1]],
                mode="markers+text",
                name=f"{s['name']}: {s.get('state', '')}",
                text=[f"{s['name']} ({s.get('cell', '')})<br>{s.get('parts', 0)} steps"],
                textposition="top center",
                marker={"size": 22, "color": colors.get(s.get("state"), "#9467bd")},
            )
        )
    fig.update_layout(
        title=title,
        height=420,
        xaxis={"visible": False, "range": [-1.6, 1.6]},
        yaxis={"visible": False, "range": [-1.5, 1.5], "scaleanchor": "x"},
        margin={"l": 0, "r": 0, "t": 40, "b": 0},
    )
    return fig
