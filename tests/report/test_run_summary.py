"""The report's tables from the flat metrics: the comparison table has methods as rows and suites as columns."""

from kw.report.run_summary import comparison_table, suite_label

METRICS = {
    "keyworld/psnr": 16.5281,
    "keyworld/ssim": 0.7064,
    "static/psnr": 15.9612,
    "static/ssim": 0.7785,
    "keyworld/object_accuracy": 0.0,
    "keyworld/libero_90_heldin/object_accuracy": 0.0,
    "retrieval/object_accuracy": 0.25,
    "retrieval/libero_90_heldin/object_accuracy": 1.0,
    "oracle/psnr": 21.9666,
    "oracle/object_accuracy": 0.95,
    "keyworld/libero_10/psnr": 16.01,
    "keyworld/libero_10/ssim": 0.681,
    "keyworld/libero_10/object_accuracy": 0.0,
    "keyworld/libero_90_heldin/psnr": 17.84,
    "keyworld/libero_90_heldin/ssim": 0.730,
    "task_mean/libero_90_heldin/psnr": 17.93,
    "task_mean/libero_90_heldin/ssim": 0.706,
    "time_total": 0.5737,
    "time_share_gap_interpolate": 0.797,
}


def test_the_comparison_table_has_methods_as_rows_and_suites_as_columns():
    table = comparison_table(METRICS)
    assert list(table.columns) == [
        "all held-out suites",
        "libero_10: two steps chained",
        "libero_90_heldin: seen tasks, new arrangements",
    ]
    assert table.loc["KeyWorld"].tolist() == ["16.53 / 0.706 / 0.00", "16.01 / 0.681 / 0.00", "17.84 / 0.730 / 0.00"]
    assert table.loc["task mean"].tolist() == ["-", "-", "17.93 / 0.706"]  # no accuracy given
    assert suite_label("libero_object") == "libero_object: new target object"
    assert suite_label("my_suite") == "my_suite"
