"""Rally points: files (rtlctl YAML, QGC .plan), checks, the all-or-nothing upload, workflows."""
