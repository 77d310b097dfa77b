"""iiir: inline inspection with an industrial robot.

A digital twin of the experiment of "Inline Inspection with an Industrial
Robot (IIIR) for Mass-Customization Production Line" (scanner, conveyor, 6R
robot, camera) and the paper's methods beside better ones. Millimetres and
seconds everywhere; see ``docs/conventions.md`` for frames and naming.
"""

import os as _os
import sys as _sys

__version__ = "0.1.0"

# Open3D switches to its WebRTC visualiser when imported in a Jupyter kernel and prints a
# banner into the cell. iiir draws with Plotly (iiir.figures.views) and never uses that visualiser;
# set OPEN3D_DISABLE_WEB_VISUALIZER=false before importing iiir to have it.
_os.environ.setdefault("OPEN3D_DISABLE_WEB_VISUALIZER", "true")


def _import_dash_without_its_comm() -> None:
    """Import Dash (Open3D's dependency) in a kernel without opening its Jupyter comm.

    On import, ``dash._jupyter`` opens a comm to a "dash" target that only Dash's own
    JupyterLab extension answers; that extension is kept out of the environment (it would
    ask for a rebuild at every start), so JupyterLab logs "Exception opening new comm" in
    the browser console. iiir runs no Dash app, so Dash gets a comm that stays in the
    kernel. Only the import is affected; every other comm is created as usual.
    """
    try:
        import comm
    except ImportError:  # not in a kernel
        return
    real = comm.create_comm
    comm.create_comm = lambda *a, **k: (
        comm.DummyComm(*a, **k) if k.get("target_name") == "dash" else real(*a, **k)
    )
    try:
        import dash  # noqa: F401
    except ImportError:
        pass
    finally:
        comm.create_comm = real


if "ipykernel" in _sys.modules and "dash" not in _sys.modules:
    _import_dash_without_its_comm()
