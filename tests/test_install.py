import importlib.util


def test_no_torchvision_beside_torch():
    """torchvision does not import beside the CPU torch build; nothing in the project may pull it in."""
    assert importlib.util.find_spec("torchvision") is None


def test_package_importable_with_entry_point():
    import kw
    from kw.tools.cli import build_parser

    assert kw.__version__
    assert build_parser().parse_args(["params", "--check"]).check
