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

_STATE = """
const a = window.jupyterapp;
if (!a) return null;
const w = a.shell.currentWidget;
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
  plotly: document.querySelectorAll('.js-plotly-plot').length,
};
"""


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

    def __enter__(self) -> Lab:
        jupyter = Path(sys.executable).parent / "jupyter"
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

    def _state(self):
        return self.driver.execute_script(_STATE)

    def run(self, notebook: str, timeout: float = 600.0, shots: Path | None = None) -> Report:
        """Open ``notebook`` (relative to the root), run all its cells, report."""
        d = self.driver
        rep = Report(notebook)
        t0 = time.monotonic()
        d.get(f"http://127.0.0.1:{self.port}/lab/tree/{notebook}?token={self.token}")
        while True:  # the notebook open, its kernel started
            st = self._state()
            if st and st["kernel"] == "idle":
                break
            if time.monotonic() - t0 > 120:
                raise RuntimeError(f"{notebook}: the kernel did not start ({st})")
            time.sleep(0.2)
        time.sleep(1.0)  # let any start-up dialog appear
        rep.dialogs = self._state()["dialogs"]
        d.execute_script("window.jupyterapp.commands.execute('notebook:run-all-cells')")
        while True:
            st = self._state()
            if st["executed"] == st["cells"] and st["kernel"] == "idle" and not st["running"]:
                break
            if st["errors"] or time.monotonic() - t0 > timeout:
                break
            time.sleep(0.5)
        time.sleep(1.5)  # outputs render
        st = self._state()
        rep.cells, rep.executed, rep.errors = st["cells"], st["executed"], st["errors"]
        rep.dialogs = max(rep.dialogs, st["dialogs"])
        rep.plotly = st["plotly"]
        rep.console = [e["message"] for e in d.get_log("browser") if e["level"] == "SEVERE"]
        rep.seconds = time.monotonic() - t0
        if shots is not None:
            shots.mkdir(parents=True, exist_ok=True)
            rep.screenshot = shots / (Path(notebook).stem + ".png")
            d.save_screenshot(str(rep.screenshot))
        d.execute_script("window.jupyterapp.commands.execute('kernelmenu:shutdown')")
        time.sleep(0.3)
        for _ in range(20):  # a confirmation dialog asks whether to shut the kernel down
            buttons = d.find_elements("css selector", ".jp-Dialog .jp-mod-accept")
            if buttons:
                buttons[0].click()
                break
            time.sleep(0.1)
        d.execute_script("window.jupyterapp.commands.execute('application:close-all')")
        time.sleep(0.5)
        return rep
