# The trajectory format and JSON.
engine_sources += files('json.cpp', 'trajectory.cpp')
