# RANSAC with minimal solvers and MSAC scoring, the transform models.
engine_sources += files('estimate.cpp')
