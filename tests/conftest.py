"""Shared fixtures: small LIBERO-schema files made by the project itself (never downloaded)."""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Callable, Dict

import numpy as np
import pytest

from kw.simulation import procedural
from kw.simulation.config import SimulateConfig
from kw.tools.smoke_copy import make_smoke_copy, run
from libero_writer import write_libero

REPO = Path(__file__).resolve().parents[1]
ARTIFACTS = REPO / "test-artifacts"  # screenshots the browser tests keep (git-ignored)


# The page checks in a real browser: Debian's chromium driven through its chromedriver (both installed by `make test`).
PAGE_STATE_JS = """return {
  videos: [...document.querySelectorAll('video')].map(v => ({src: v.currentSrc, ready: v.readyState,
           error: v.error && v.error.code, width: v.videoWidth, duration: v.duration, current: v.currentTime})),
  images: [...document.images].map(i => ({src: i.currentSrc, complete: i.complete, width: i.naturalWidth})),
  page_width: document.documentElement.scrollWidth, window_width: document.documentElement.clientWidth}"""


def open_in_chromium(page: Path, screenshot: Path, timeout: float = 60, width: int = 1400) -> dict:
    """Load ``page`` in headless Chromium ``width`` pixels wide, wait until every ``<video>`` can play (readyState
    >= 3, HAVE_FUTURE_DATA) or has failed, and every image has finished; keep a full-page screenshot. Returns the
    page's ``{"videos": [...], "images": [...], "page_width", "window_width"}`` as the browser reports them (a page
    wider than its window scrolls sideways)."""
    from selenium import webdriver
    from selenium.common.exceptions import TimeoutException
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.support.ui import WebDriverWait

    browser, driver_path = shutil.which("chromium"), shutil.which("chromedriver")
    assert browser and driver_path, (
        "chromium and chromedriver are needed (make test installs them: apt-get install chromium chromium-driver)"
    )
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for arg in (
        "--headless=new",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-dev-shm-usage",
        f"--window-size={width},900",
    ):
        options.add_argument(arg)
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    try:
        driver.get(page.resolve().as_uri())

        def settled(d) -> bool:
            state = d.execute_script(PAGE_STATE_JS)
            return all(v["ready"] >= 3 or v["error"] for v in state["videos"]) and all(
                i["complete"] for i in state["images"]
            )

        try:
            WebDriverWait(driver, timeout).until(settled)
        except TimeoutException:
            pass  # the caller's assertions say which element never got there
        state = driver.execute_script(PAGE_STATE_JS)
        driver.set_window_size(width, driver.execute_script("return document.documentElement.scrollHeight"))
        screenshot.parent.mkdir(parents=True, exist_ok=True)
        driver.save_screenshot(str(screenshot))
    finally:
        driver.quit()
    return state


@pytest.fixture
def make_libero(tmp_path: Path) -> Callable:
    """``make_libero(suite, name, demos, **kw)`` writes ``tmp_path/raw/<suite>/<name>_demo.hdf5``."""

    def make(suite: str, name: str, demos: Dict[str, Dict[str, np.ndarray]], **kw) -> Path:
        return write_libero(tmp_path / "raw" / suite / f"{name}_demo.hdf5", demos, **kw)

    return make


@pytest.fixture(scope="session")
def procedural_root(tmp_path_factory) -> Path:
    """All five suites of the procedural source at toy size (one task per held-out suite)."""
    root = tmp_path_factory.mktemp("procedural")
    procedural.generate(
        root, SimulateConfig(train_tasks=2, eval_tasks=1, demos_per_task=3, eval_demos_per_task=3, image_size=64)
    )
    return root


@pytest.fixture(scope="session")
def keyframed(procedural_root, tmp_path_factory) -> Dict[str, Path]:
    """Prepared (32x32) procedural episodes and their RDP key frames at ratio 0.2 (K = 17)."""
    from kw.data.config import PrepareConfig
    from kw.data.prepare import prepare_dataset
    from kw.keyframes.config import KeyframesConfig
    from kw.keyframes.select import build_keyframes

    root = tmp_path_factory.mktemp("keyframed")
    prepare_dataset(procedural_root, root / "prepared", PrepareConfig(height=32, width=32))
    build_keyframes(root / "prepared", root / "keyframes", KeyframesConfig(), 0.2)
    return {"prepared": root / "prepared", "keyframes": root / "keyframes"}


# ------------------------------------------------------------------------------------------ end to end (tests/e2e)
TRAINING = {"train_vae", "train_gap", "train_interp", "train_generator"}
DOWNSTREAM = {"rollout", "evaluate", "report"}
SIMULATE = "simulate@raw"  # dvc.yaml's simulate foreach with data.source=simulate (kw.data.config)
ALL_STAGES = {SIMULATE, "prepare", "keyframes"} | TRAINING | DOWNSTREAM
SNAPSHOT = ("dvc.lock", "metrics", "dvclive", "data/rollout/rollout.h5", "reports/evaluate/episodes.csv")


def ran(proc) -> set:
    """The stages a ``dvc repro`` / ``dvc exp run`` ran, from its output."""
    return {
        line.split("'")[1] for line in (proc.stdout + proc.stderr).splitlines() if line.startswith("Running stage '")
    }


@pytest.fixture(scope="session")
def smoke_repo(tmp_path_factory) -> Path:
    """A git + DVC copy of the working tree whose default profile is smoke, after one `dvc repro` (the session's
    uninterrupted run). Tests may change it afterwards (exp runs, commits); ``<repo>/../snapshot`` keeps the first
    run's lock, metrics, rollout file and evaluation table as they were."""
    repo = make_smoke_copy(REPO, tmp_path_factory.mktemp("repo"))
    first = run(["dvc", "repro"], repo)
    assert ran(first) == ALL_STAGES, first.stdout
    snapshot = repo.parent / "snapshot"
    for rel in SNAPSHOT:
        (snapshot / rel).parent.mkdir(parents=True, exist_ok=True)
        copy = shutil.copytree if (repo / rel).is_dir() else shutil.copy2
        copy(repo / rel, snapshot / rel)
    return repo


def corrupt_global_heap(path: Path) -> Path:
    """8 bytes of a task file from :func:`write_libero` changed so that libhdf5 2.0 loops forever (SIGINT
    ignored) reading ``data.attrs["problem_info"]``: the last object of the attributes' global heap collection
    (``GCOL``; object header = index u16, refcount u16, reserved u32, size u64) gets index 3, refcount 1 and
    size 80, past its 11 bytes. Found by flipping 8 random bytes in the heap (the reader fuzz)."""
    import struct

    data = bytearray(path.read_bytes())
    pos = data.find(b"GCOL") + 16  # signature, version, reserved, collection size
    last = None
    while struct.unpack_from("<H", data, pos)[0] != 0:  # index 0: the free space after the last object
        last = pos
        pos += 16 + (struct.unpack_from("<Q", data, pos + 8)[0] + 7) // 8 * 8
    struct.pack_into("<HHIQ", data, last, 3, 1, 0, 80)
    path.write_bytes(data)
    return path
