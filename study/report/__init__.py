"""The report: number formats (numbers), section builders (nominal, tolerance, inference), renderers and the
report directory (render), figures, and the run manifest."""
