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

subdir('engine')
engine_tests = executable('engine-tests', engine_test_sources,
  include_directories: include_directories('engine', '.'),
  dependencies: [aeromosaic_sim_dep, gtest_dep],
  link_language: 'cpp')
test('engine', engine_tests, env: test_env, timeout: 600, protocol: 'gtest')
# The thread budget from the environment.
budget_env = environment()
budget_env.set('AEROMOSAIC_THREADS', '3')
test('engine-thread-budget', engine_tests, args: ['--gtest_filter=Parallel.*'], env: budget_env, protocol: 'gtest')

subdir('gst')
