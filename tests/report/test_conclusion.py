"""The run's findings in words: each with its one number, worded by what the numbers say, written the same for the
page and the README."""

from kw.report.conclusion import Finding, as_html, as_markdown, conclusion

SEEN = "libero_90_heldin"
METRICS = {
    f"{SEEN}/episodes": 27,
    "episodes": 40,
    f"oracle/{SEEN}/object_accuracy": 26 / 27,
    f"keyworld/{SEEN}/object_accuracy": 1 / 27,
    f"vae/{SEEN}/object_accuracy": 20 / 27,
    "keyworld/object_accuracy": 0.0,
    "vae/object_accuracy": 0.65,
    f"retrieval/{SEEN}/object_accuracy": 3 / 27,
}
CLAIMS = {f"{SEEN}/keyworld-static/psnr/{p}": v for p, v in (("difference", 1.6912), ("low", 1.31), ("high", 2.03))}


def test_five_findings_each_with_its_number():
    found = conclusion(METRICS, CLAIMS)
    assert [f.lead for f in found] == [
        "The interpolation half works.",
        "The generator does not read the scene yet.",
        "Held out it does not generalise.",
        "Its PSNR beats copying the first frame.",
        "Memory earns little.",
    ]
    assert "move the right cube in 26 of 27 seen-task episodes" in found[0].detail
    assert "moves the right cube in 1 of 27 seen-task episodes" in found[1].detail and "reach 20." in found[1].detail
    assert "0 of 40 episodes" in found[2].detail and found[2].detail.endswith("the VAE ceiling: 26.")
    assert "+1.69 dB [1.31, 2.03]" in found[3].detail
    assert "3 of 27 seen-task episodes" in found[4].detail


def test_the_words_follow_the_numbers():
    better = {**METRICS, f"keyworld/{SEEN}/object_accuracy": 19 / 27, "keyworld/object_accuracy": 0.5}
    held = {**CLAIMS, f"{SEEN}/keyworld-static/psnr/low": -0.2}
    leads = [f.lead for f in conclusion(better, held)]
    assert "The generator reads the scene." in leads and "Held out it generalises in part." in leads
    assert "Its PSNR matches copying the first frame." in leads  # the interval holds 0


def test_a_finding_whose_metrics_are_missing_is_left_out():
    assert conclusion({"episodes": 40, "keyworld/psnr": 16.0}, {}) == []  # real LIBERO: no judge, no claims


def test_markdown_and_html_say_the_same():
    findings = [Finding("A <b>.", "x " * 80 + "end.")]
    md = as_markdown(findings)
    assert md.startswith("- **A <b>.** x x") and md.endswith("end.\n")
    assert all(len(line) <= 118 for line in md.splitlines()) and md.splitlines()[1].startswith("  x")
    assert as_html(findings).startswith('<ul class="conclusion"><li><strong>A &lt;b&gt;.</strong> x x')


def test_nothing_moved_is_never_read_as_reaching_the_ceiling():
    """A ceiling of 0 (true key frames that the judge also misses) does not make 0 of 27 "reads the scene"."""
    nothing = {**METRICS, f"vae/{SEEN}/object_accuracy": 0.0, f"keyworld/{SEEN}/object_accuracy": 0.0}
    assert "The generator does not read the scene yet." in [f.lead for f in conclusion(nothing, CLAIMS)]
