"""The README's pictures, from the committed run's report (``make docs-assets``): ``docs/assets/teaser.gif`` (the
``report`` stage's ``reports/site/teaser.gif``) and ``docs/assets/report.png``, a screenshot of
``reports/index.html`` in headless Chromium (Debian's ``chromium``), 1400 pixels wide as the page is tested."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from pathlib import Path

from kw.errors import InputError
from kw.io import atomic_path

WIDTH, HEIGHT = 1400, 1800  # the screenshot's viewport: the verdict, the table and the first videos


def write_docs_assets(repo: str | Path = ".", out_dir: str | Path = "docs/assets") -> list:
    """Copy the teaser and take the screenshot; returns the files written. Each is written under a temporary name
    and renamed, so a failure leaves the previous one."""
    repo, out_dir = Path(repo), Path(repo) / out_dir
    page, teaser = repo / "reports" / "index.html", repo / "reports" / "site" / "teaser.gif"
    for path in (page, teaser):
        if not path.is_file():
            raise InputError(f"{path}: missing (run `dvc repro` first: the report stage writes it)")
    browser = shutil.which("chromium")
    if browser is None:
        raise InputError("chromium not found (apt-get install chromium): it takes the report's screenshot")
    out_dir.mkdir(parents=True, exist_ok=True)
    with atomic_path(out_dir / "teaser.gif") as tmp:
        shutil.copyfile(teaser, tmp)
    with atomic_path(out_dir / "report.png") as tmp, tempfile.TemporaryDirectory(prefix="kw-shot-") as scratch:
        shot = Path(scratch) / "report.png"  # chromium picks the image format by the name's suffix
        run = subprocess.run(
            [
                browser,
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--hide-scrollbars",
                f"--window-size={WIDTH},{HEIGHT}",
                "--virtual-time-budget=8000",
                f"--screenshot={shot}",
                page.resolve().as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
        if run.returncode != 0 or not shot.is_file() or shot.stat().st_size == 0:
            raise InputError(
                f"{page}: chromium made no screenshot (exit {run.returncode}): {' '.join(run.stderr.split())[-300:]}"
            )
        shutil.copyfile(shot, tmp)
    return [out_dir / "teaser.gif", out_dir / "report.png"]
