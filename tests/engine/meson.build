# The engine's unit tests, one folder per concern as in src/ (helpers shared
# by several folders stay here).
engine_test_sources = files(
  'core/parallel_test.cpp',
  'features/orb_test.cpp',
  'features/orb_core_test.cpp',
  'features/cuda_orb_test.cpp',
  'matching/hash_tables_test.cpp',
  'matching/matcher_test.cpp',
  'matching/cuda_matcher_test.cpp',
  'geometry/estimate_test.cpp',
  'tracking/tracker_test.cpp',
  'mosaic/canvas_test.cpp',
  'mosaic/device_canvas_test.cpp',
  'mosaic/seams_test.cpp',
  'sim/fidelity_test.cpp',
  'io/json_test.cpp',
  'io/locale_test.cpp',
)
