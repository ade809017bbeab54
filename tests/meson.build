# Unit tests (GoogleTest) for the engine and GstHarness tests for the elements.
subdir('fuzz')
if fuzzing
  subdir_done()  # a fuzzing build runs the fuzzers only
endif
gtest_dep = dependency('gtest', main: true, required: get_option('tests'))
if not gtest_dep.found()
  subdir_done()
endif

shared_data = meson.project_source_root() / '..' / 'shared' / 'data'
test_env = environment()
test_env.set('AEROMOSAIC_SHARED_DATA', shared_data)

engine_tests = executable('engine-tests',
  'engine/hash_tables_test.cpp',
  'engine/matcher_test.cpp',
  'engine/estimate_test.cpp',
  'engine/orb_test.cpp',
  'engine/orb_core_test.cpp',
  'engine/tracker_test.cpp',
  'engine/canvas_test.cpp',
  'engine/json_test.cpp',
  'engine/parallel_test.cpp',
  'engine/device_canvas_test.cpp',
  'engine/cuda_matcher_test.cpp',
  'engine/cuda_orb_test.cpp',
  dependencies: [aeromosaic_dep, gtest_dep],
  link_language: 'cpp')
test('engine', engine_tests, env: test_env, timeout: 600, protocol: 'gtest')

subdir('gst')
