"""The report's words and tables from the flat metrics and claims: the verdict states measured comparisons with
their intervals, the comparison table has methods as rows and suites as columns."""

from kw.report.run_summary import comparison_table, suite_label, verdict

METRICS = {"keyworld/psnr": 16.5281, "keyworld/ssim": 0.7064, "static/psnr": 15.9612, "static/ssim": 0.7785,
           "keyworld/object_accuracy": 0.0, "keyworld/libero_90_heldin/object_accuracy": 0.0,
           "retrieval/object_accuracy": 0.25, "retrieval/libero_90_heldin/object_accuracy": 1.0,
           "oracle/psnr": 21.9666, "oracle/object_accuracy": 0.95,
           "keyworld/libero_10/psnr": 16.01, "keyworld/libero_10/ssim": 0.681, "keyworld/libero_10/object_accuracy": 0.0,
           "keyworld/libero_90_heldin/psnr": 17.84, "keyworld/libero_90_heldin/ssim": 0.730,
           "task_mean/libero_90_heldin/psnr": 17.93, "task_mean/libero_90_heldin/ssim": 0.706,
           "time_total": 0.5737, "time_share_gap_interpolate": 0.797}
CLAIMS = {"keyworld-static/psnr/difference": 0.5676, "keyworld-static/psnr/low": 0.4291,
          "keyworld-static/psnr/high": 0.7010, "keyworld-static/ssim/difference": -0.0720,
          "keyworld-static/ssim/low": -0.0775, "keyworld-static/ssim/high": -0.0666,
          "libero_90_heldin/keyworld-retrieval/psnr/difference": 0.1779,
          "libero_90_heldin/keyworld-retrieval/psnr/low": -0.1911,
          "libero_90_heldin/keyworld-retrieval/psnr/high": 0.5335}


def test_the_verdict_states_each_comparison_with_its_interval():
    text = " ".join(verdict(METRICS, CLAIMS))
    assert "KeyWorld scores 16.53 dB PSNR and 0.706 SSIM; copying the first frame scores 15.96 dB and 0.778." in text
    assert "PSNR is higher (+0.57 dB, 95% interval [0.43, 0.70]), its SSIM lower (-0.072, 95% interval" in text
    assert "right object in 0% of held-out episodes and 0% of seen-task episodes; the nearest training episode " \
           "moves it in 25% and 100%." in text
    assert "On seen tasks KeyWorld's PSNR is not significantly different (+0.18 dB" in text
    assert "reach 21.97 dB and 95% object accuracy; generating the key frames costs 5.44 dB of that." in text
    assert "An episode takes 0.574 s, 80% of it in gap estimation and interpolation." in text


def test_the_verdict_leaves_out_what_the_run_lacks():
    lines = verdict({"keyworld/psnr": 16.0, "keyworld/ssim": 0.7, "static/psnr": 15.0, "static/ssim": 0.8}, {})
    assert lines == ["On the held-out suites KeyWorld scores 16.00 dB PSNR and 0.700 SSIM; copying the first frame "
                     "scores 15.00 dB and 0.800."]  # no accuracy (real LIBERO), no claims, no timing


def test_the_comparison_table_has_methods_as_rows_and_suites_as_columns():
    table = comparison_table(METRICS)
    assert list(table.columns) == ["all held-out suites", "libero_10: two steps chained",
                                   "libero_90_heldin: seen tasks, new arrangements"]
    assert table.loc["KeyWorld"].tolist() == ["16.53 / 0.706 / 0.00", "16.01 / 0.681 / 0.00", "17.84 / 0.730 / 0.00"]
    assert table.loc["task mean"].tolist() == ["-", "-", "17.93 / 0.706"]  # no accuracy given
    assert suite_label("libero_object") == "libero_object: new target object"
    assert suite_label("my_suite") == "my_suite"
