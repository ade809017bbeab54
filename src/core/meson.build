# Backends and their choice, the helper-thread pool, image views, atomic file writes.
engine_sources += files('backend.cpp', 'parallel.cpp', 'files.cpp')
