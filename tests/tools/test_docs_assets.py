"""make docs-assets: the README's GIF is the report's, and the screenshot is the page as Chromium draws it."""

import cv2
import pytest

from kw.errors import InputError
from kw.tools.docs_assets import HEIGHT, WIDTH, write_docs_assets


def test_the_assets_are_the_reports_gif_and_a_screenshot_of_its_page(tmp_path):
    (tmp_path / "reports" / "site").mkdir(parents=True)
    (tmp_path / "reports" / "index.html").write_text('<html><body style="background:#ff0000"><h1>x</h1></body></html>')
    (tmp_path / "reports" / "site" / "teaser.gif").write_bytes(b"GIF89a fake")
    gif, png = write_docs_assets(tmp_path)
    assert gif.read_bytes() == b"GIF89a fake"
    shot = cv2.imread(str(png))
    assert shot.shape[:2] == (HEIGHT, WIDTH)
    assert (shot[HEIGHT // 2, WIDTH // 2] == (0, 0, 255)).all()  # the page's red background, in BGR


def test_without_a_report_it_says_what_to_run(tmp_path):
    with pytest.raises(InputError, match=r"index.html: missing \(run `dvc repro` first"):
        write_docs_assets(tmp_path)
    assert not (tmp_path / "docs").exists()
