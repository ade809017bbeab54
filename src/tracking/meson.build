# Registration to keyframes, fall-backs, re-localisation and segments.
engine_sources += files('tracker.cpp')
