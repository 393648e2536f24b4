"""The test tree collects as one suite: pytest imports test modules and conftest files by basename (no
``__init__.py``), so two files of one name in different folders collide when the whole suite runs."""

from collections import Counter
from pathlib import Path

TESTS = Path(__file__).resolve().parent


def test_test_modules_have_distinct_basenames_and_there_is_one_conftest():
    names = Counter(p.name for p in TESTS.rglob("*.py"))
    assert [n for n, c in names.items() if c > 1] == []
    assert [p.relative_to(TESTS).as_posix() for p in TESTS.rglob("conftest.py")] == ["conftest.py"]
