"""Drive JupyterLab in a real browser (Debian's Chromium through Selenium) for the tests.

:class:`Lab` starts ``jupyter lab`` on 127.0.0.1 with the app exposed to the page, opens
notebooks in a headless Chromium, runs their cells through JupyterLab's command registry
and reports what a user would see: dialogs, error outputs, console errors, and whether the
interactive Plotly views rendered.
"""

from __future__ import annotations

import os
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
CHROMEDRIVER = shutil.which("chromedriver")

_FIND = """
const a = window.jupyterapp;
if (!a) return null;
const w = Array.from(a.shell.widgets('main')).find(
    x => x.context && x.context.path === arguments[0]);
"""
_STATE = (
    _FIND
    + """
if (!w || !w.sessionContext || !w.content) return null;
const s = w.sessionContext.session;
const k = s && s.kernel;
const cells = w.content.widgets.filter(c => c.model.type === 'code');
return {
  kernel: k ? k.status : null,
  executed: cells.filter(c => c.model.executionCount !== null).length,
  running: cells.filter(c => c.promptNode && c.promptNode.textContent.includes('*')).length,
  cells: cells.length,
  errors: cells.flatMap(c => c.model.outputs.toJSON()
      .filter(o => o.output_type === 'error').map(o => o.ename + ': ' + o.evalue)),
  dialogs: document.querySelectorAll('.jp-Dialog').length,
  plotly: w.node.querySelectorAll('.js-plotly-plot').length,
};
"""
)
# shut the kernel down and close the notebook without saving it
_CLOSE = (
    _FIND
    + """
const done = arguments[arguments.length - 1];
if (!w) { done(null); return; }
w.sessionContext.shutdown().catch(() => null).then(() => {
  w.context.model.dirty = false;
  w.dispose();
  done(true);
});
"""
)


@dataclass
class Report:
    notebook: str
    cells: int = 0
    executed: int = 0
    errors: list[str] = field(default_factory=list)
    dialogs: int = 0
    plotly: int = 0
    console: list[str] = field(default_factory=list)
    seconds: float = 0.0
    screenshot: Path | None = None


class Lab:
    """A JupyterLab server and a headless Chromium looking at it; stops both on exit."""

    def __init__(self, root: Path = ROOT, env: dict | None = None):
        self.root = root
        s = socket.socket()
        s.bind(("127.0.0.1", 0))
        self.port = s.getsockname()[1]
        s.close()
        self.token = os.urandom(12).hex()
        self.runtime = tempfile.mkdtemp(prefix="iiir-lab-")
        self.env = {**os.environ, **(env or {}), "JUPYTER_RUNTIME_DIR": self.runtime}
        self.server = None
        self.driver = None
        self.start_dialogs = 0
        self.start_console: list[str] = []

    def __enter__(self) -> Lab:
        jupyter = Path(sys.executable).parent / "jupyter"
        settings = Path(self.runtime) / "settings"
        (settings / "@jupyterlab/docmanager-extension").mkdir(parents=True)
        (settings / "@jupyterlab/docmanager-extension/plugin.jupyterlab-settings").write_text(
            '{"autosave": false}'
        )
        self.log = open(Path(self.runtime) / "lab.log", "wb")
        self.server = subprocess.Popen(
            [
                str(jupyter),
                "lab",
                "--no-browser",
                "--ip=127.0.0.1",
                f"--port={self.port}",
                f"--IdentityProvider.token={self.token}",
                "--LabApp.expose_app_in_browser=True",
                f"--ServerApp.root_dir={self.root}",
                "--allow-root",
                # this server's own settings and workspaces: autosave off, no layout
                # restored from a user's earlier sessions
                f"--LabApp.user_settings_dir={settings}",
                f"--LabApp.workspaces_dir={Path(self.runtime) / 'workspaces'}",
                # checkpoints in the runtime folder too: nothing is left beside the notebooks
                f"--FileCheckpoints.checkpoint_dir={Path(self.runtime) / 'checkpoints'}",
            ],
            env=self.env,
            stdout=self.log,
            stderr=subprocess.STDOUT,
        )
        t0 = time.monotonic()
        while True:
            try:
                socket.create_connection(("127.0.0.1", self.port), 0.2).close()
                break
            except OSError:
                if time.monotonic() - t0 > 60 or self.server.poll() is not None:
                    self.__exit__(None, None, None)
                    raise RuntimeError("JupyterLab did not start") from None
                time.sleep(0.2)
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service

        opts = Options()
        opts.binary_location = CHROMIUM
        for a in (
            "--headless=new",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--window-size=1400,1000",
        ):
            opts.add_argument(a)
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=opts)
        self.driver.set_script_timeout(60)
        self.driver.get(f"http://127.0.0.1:{self.port}/lab?token={self.token}")
        t0 = time.monotonic()
        while not self.driver.execute_script(
            "return !!(window.jupyterapp && window.jupyterapp.shell"
            " && document.querySelector('#jp-main-dock-panel'))"
        ):
            if time.monotonic() - t0 > 90:
                self.__exit__(None, None, None)
                raise RuntimeError("JupyterLab did not load in the browser")
            time.sleep(0.2)
        time.sleep(2.0)  # let any start-up dialog appear
        # the file browser closed: screenshots show the notebook
        self.driver.execute_script(
            "window.jupyterapp.commands.execute('application:toggle-left-area')"
        )
        self.start_dialogs = self.dialogs()
        self.start_console = [
            e["message"] for e in self.driver.get_log("browser") if e["level"] == "SEVERE"
        ]
        return self

    def __exit__(self, *exc) -> None:
        if self.driver is not None:
            try:
                self.driver.quit()
            except Exception:  # noqa: BLE001 - the browser may be gone already
                pass
        if self.server is not None and self.server.poll() is None:
            self.server.terminate()
            try:
                self.server.wait(timeout=20)
            except subprocess.TimeoutExpired:
                self.server.kill()
                self.server.wait(timeout=10)
        shutil.rmtree(self.runtime, ignore_errors=True)

    def dialogs(self) -> int:
        """How many dialogs sit over the page now."""
        return self.driver.execute_script("return document.querySelectorAll('.jp-Dialog').length")

    def wait_for_dialog(self, seconds: float) -> int:
        """The number of dialogs once one shows, or after ``seconds``."""
        t0 = time.monotonic()
        while (n := self.dialogs()) == 0 and time.monotonic() - t0 < seconds:
            time.sleep(0.1)
        return n

    def close_dialogs(self) -> None:
        for b in self.driver.find_elements("css selector", ".jp-Dialog .jp-mod-reject"):
            b.click()
        for b in self.driver.find_elements("css selector", ".jp-Dialog .jp-mod-accept"):
            b.click()
        time.sleep(0.3)

    def _state(self, notebook: str):
        return self.driver.execute_script(_STATE, notebook)

    def open(self, notebook: str, timeout: float = 120.0, shots: Path | None = None) -> Report:
        """Open ``notebook`` (relative to the root) as it was saved, with its outputs, run
        nothing, and report what a user sees (dialogs, error outputs, console errors, the
        interactive views drawn); close it without saving."""
        rep, t0 = Report(notebook), time.monotonic()
        self._open(notebook, timeout)
        time.sleep(2.0)  # outputs render, any dialog appears
        self._report(notebook, rep, t0, shots)
        self.driver.execute_async_script(_CLOSE, notebook)
        return rep

    def _open(self, notebook: str, timeout: float) -> None:
        """Open ``notebook`` in the page already loaded; until its cells are there and its
        kernel has started."""
        t0 = time.monotonic()
        self.driver.execute_script(
            "window.jupyterapp.commands.execute('docmanager:open',"
            " {path: arguments[0], factory: 'Notebook'})",
            notebook,
        )
        while True:
            st = self._state(notebook)
            if st and st["cells"] and st["kernel"] == "idle":
                return
            if time.monotonic() - t0 > timeout:
                raise RuntimeError(f"{notebook}: the notebook did not open ({st})")
            time.sleep(0.2)

    def _report(self, notebook: str, rep: Report, t0: float, shots: Path | None) -> None:
        d = self.driver
        st = self._state(notebook)
        rep.cells, rep.executed, rep.errors = st["cells"], st["executed"], st["errors"]
        rep.dialogs = max(rep.dialogs, self.dialogs())
        rep.plotly = st["plotly"]
        rep.console = [e["message"] for e in d.get_log("browser") if e["level"] == "SEVERE"]
        rep.seconds = time.monotonic() - t0
        if shots is not None:
            shots.mkdir(parents=True, exist_ok=True)
            rep.screenshot = shots / (Path(notebook).stem + ".png")
            # show the first interactive view, where there is one, else the notebook's end
            d.execute_script(
                _FIND + "const p = w && w.node.querySelector('.js-plotly-plot');"
                " if (p) p.scrollIntoView({block: 'center'});",
                notebook,
            )
            time.sleep(0.8)
            d.save_screenshot(str(rep.screenshot))

    def run(self, notebook: str, timeout: float = 600.0, shots: Path | None = None) -> Report:
        """Open ``notebook`` (relative to the root), run all its cells, report, close it.

        The notebook is opened in the page already loaded (no navigation, so no unload
        prompt) and closed without saving: autosave is off in this server's settings and
        the notebooks on disk keep no outputs.
        """
        d = self.driver
        rep = Report(notebook)
        t0 = time.monotonic()
        self._open(notebook, 120.0)
        time.sleep(1.0)  # let any start-up dialog appear
        rep.dialogs = self.dialogs()
        d.execute_script("window.jupyterapp.commands.execute('notebook:run-all-cells')")
        while True:
            st = self._state(notebook)
            if st["executed"] == st["cells"] and st["kernel"] == "idle" and not st["running"]:
                break
            if st["errors"] or time.monotonic() - t0 > timeout:
                break
            time.sleep(0.5)
        time.sleep(1.5)  # outputs render
        self._report(notebook, rep, t0, shots)
        d.execute_async_script(_CLOSE, notebook)
        return rep
