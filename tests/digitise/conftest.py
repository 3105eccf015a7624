"""Fixtures of the digitiser tests: sample paths, truth, a real `spinal digitise` process, headless chromium."""

from __future__ import annotations

import os
import select
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "boy11"
SCANS = SAMPLE / "scans"
FILM1, FILM2 = SCANS / "flexion.0_film1.png", SCANS / "flexion.0_film2.png"
PHANTOM1, PHANTOM2 = SCANS / "phantom_film1.png", SCANS / "phantom_film2.png"
SCAN_SETUP = SCANS / "setup.toml"
POSTURE = "flexion.0"
CHROMIUM, CHROMEDRIVER = "/usr/bin/chromium", "/usr/bin/chromedriver"


@pytest.fixture(scope="session")
def truth_px() -> pd.DataFrame:
    """Noise-free pixel positions of every mark, bead and landmark on the sample scans."""
    return pd.read_csv(SCANS / "truth" / "marks_px.csv", comment="#")


@pytest.fixture(scope="session")
def truth_world() -> pd.DataFrame:
    frame = pd.read_csv(SAMPLE / "stereo" / "truth" / "landmarks.csv", comment="#")
    return frame[frame["posture"] == POSTURE].set_index("landmark")


def truth_xy(truth: pd.DataFrame, image: str, kind: str, ids) -> "np.ndarray":  # noqa: F821
    rows = truth[(truth["image"] == image) & (truth["kind"] == kind)].set_index("id")
    return rows.loc[list(ids), ["column_px", "row_px"]].to_numpy(float)


class DigitiserProcess:
    """`spinal digitise` run as a separate process (so it can be killed), on a free port of 127.0.0.1."""

    def __init__(self, readings: Path, extra=()):
        command = [sys.executable, "-m", "spinal.cli", "digitise", str(FILM1), str(FILM2), "--setup", str(SCAN_SETUP),
                   "--subject", str(SAMPLE), "--readings", str(readings), "--posture", POSTURE, *extra]
        self.process = subprocess.Popen(command, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.url = self._wait_for_url(timeout=60)

    def _wait_for_url(self, timeout: float) -> str:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            ready, _, _ = select.select([self.process.stdout], [], [], max(0.0, deadline - time.monotonic()))
            if not ready:
                break
            line = self.process.stdout.readline()
            if not line:
                break
            if "serving http://" in line:
                return line.split("serving ")[1].split()[0]
        self.kill()
        raise RuntimeError(f"spinal digitise did not start: {self.process.stderr.read()}")

    def kill(self) -> None:
        """SIGKILL: no chance to flush or clean up (the crash case)."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGKILL)
        self.process.wait(timeout=10)
        for stream in (self.process.stdout, self.process.stderr):
            stream.close()


@pytest.fixture
def digitiser_factory():
    started = []

    def start(readings: Path, extra=()) -> DigitiserProcess:
        process = DigitiserProcess(readings, extra)
        started.append(process)
        return process

    yield start
    for process in started:
        process.kill()


@pytest.fixture(scope="session")
def browser():
    """Headless Debian chromium through chromedriver, with a fresh profile."""
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    if not (os.access(CHROMIUM, os.X_OK) and os.access(CHROMEDRIVER, os.X_OK)):
        pytest.fail("chromium and chromedriver are needed (apt-get install -y chromium chromium-driver; .ci/run does it)")
    profile = tempfile.mkdtemp(prefix="spinal-chromium-")
    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    for flag in ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--disable-dev-shm-usage", f"--user-data-dir={profile}", "--window-size=1600,1200",
                 "--force-device-scale-factor=1"):
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=Service(CHROMEDRIVER))
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()
    shutil.rmtree(profile, ignore_errors=True)
