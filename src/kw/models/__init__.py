"""The learned parts of the pipeline: key-frame generator, gap estimator, interpolator."""
