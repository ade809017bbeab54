gst_check_dep = dependency('gstreamer-check-1.0', version: '>= 1.22', required: get_option('tests'))
if not gst_check_dep.found()
  subdir_done()
endif
gtest_nomain_dep = dependency('gtest', main: false)

gst_app_dep = dependency('gstreamer-app-1.0', version: '>= 1.22', required: get_option('tests'))
element_tests = executable('element-tests', 'main.cpp', 'elements_test.cpp', 'faults_test.cpp', 'frameconvert_test.cpp',
  'locale_test.cpp',
  frameconvert_src,
  include_directories: [gst_common_inc, include_directories('..')],
  dependencies: [aeromosaic_sim_dep, meta_dep, gst_check_dep, gst_app_dep, gtest_nomain_dep, gst_cuda_dep],
  link_language: 'cpp')

# Hermetic plugin loading: a folder of links to the few system plugins the
# tests use (not every plugin installed: the tests load plugins in-process,
# and a third-party plugin's start-up leaks would fail the sanitizer and
# valgrind runs), this build's plugin, and a registry of the tests' own.
# nvcodec (cudaupload) only in CUDA builds, for the CUDA-memory tests.
gst_plugins_dir = gst_dep.get_variable(pkgconfig: 'pluginsdir')
test_system_plugins = ['coreelements', 'app', 'videoconvertscale', 'videotestsrc', 'jpeg', 'multifile', 'png',
  'typefindfunctions', 'rawparse']
if cuda_enabled
  test_system_plugins += 'nvcodec'
endif
test_plugins_dir = meson.current_build_dir() / 'system-plugins'
run_command('sh', '-c', 'rm -rf "$1" && mkdir -p "$1" && dir=$1 src=$2 && shift 2 && for p; do ' +
  'if [ -f "$src/libgst$p.so" ]; then ln -s "$src/libgst$p.so" "$dir/"; fi; done',
  'sh', test_plugins_dir, gst_plugins_dir, test_system_plugins, check: true)
gst_env = environment()
gst_env.set('GST_PLUGIN_SYSTEM_PATH_1_0', test_plugins_dir)
gst_env.set('GST_PLUGIN_PATH_1_0', plugin_dir)
gst_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-elements.bin')
gst_env.set('GST_DEBUG', '*:1')
# Load plugins in the test process itself: also what lets a sanitizer build
# (-Db_sanitize=address,undefined) load the instrumented plugin.
gst_env.set('GST_REGISTRY_FORK', 'no')
test('elements', element_tests, env: gst_env, timeout: 600, protocol: 'gtest', depends: gst_plugin)

# A NULL -> PLAYING -> NULL cycle under valgrind: definite leaks fail the test
# (GLib's and GStreamer's one-time type and registry allocations stay
# "reachable" or "possibly lost", which valgrind does not count as errors).
cycle = executable('state-cycle', 'cycle.cpp',
  dependencies: [aeromosaic_sim_dep, gst_dep, gst_app_dep, gst_video_dep],
  link_language: 'cpp')
valgrind = find_program('valgrind', required: false)
if valgrind.found() and get_option('b_sanitize') == 'none'
  test('valgrind-state-cycle', valgrind,
    args: ['--leak-check=full', '--errors-for-leak-kinds=definite', '--error-exitcode=1',
           '--suppressions=' + meson.current_source_dir() / 'valgrind.supp', '--gen-suppressions=all',
           cycle, meson.current_build_dir()],
    env: gst_env, suite: 'valgrind', timeout: 1200, depends: gst_plugin)
endif

# pipelines/element-times.sh through gst-launch-1.0 (the system's binary
# and plugins, the latency tracer among them, so not in sanitizer builds).
if get_option('b_sanitize') == 'none'
  times_env = environment()
  times_env.set('GST_PLUGIN_PATH_1_0', plugin_dir)
  times_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-element-times.bin')
  test('element-times', find_program('bash'),
    args: [meson.current_source_dir() / 'element_times_test.sh',
           meson.project_source_root() / 'pipelines' / 'element-times.sh'],
    env: times_env, timeout: 300, depends: gst_plugin)
endif

# The pipeline scripts (synthetic-flight, image-sequence, video-file) through
# gst-launch-1.0, as element-times: the system's plugins, not in sanitizer
# builds.
if get_option('b_sanitize') == 'none'
  scripts_env = environment()
  scripts_env.set('GST_PLUGIN_PATH_1_0', plugin_dir)
  scripts_env.set('GST_REGISTRY_1_0', meson.current_build_dir() / 'registry-pipelines.bin')
  scripts_env.set('AEROMOSAIC_BUILD', meson.project_build_root())
  test('pipelines', find_program('bash'),
    args: [meson.current_source_dir() / 'pipelines_test.sh', meson.project_source_root() / 'pipelines'],
    env: scripts_env, timeout: 300, depends: [gst_plugin, render_flight, metrics_tool])
endif

# meson install into a scratch DESTDIR, and the plugin loaded from there
# through GST_PLUGIN_PATH (not in sanitizer builds: gst-inspect-1.0 would
# load an instrumented plugin without the sanitizer runtime). With
# introspection, tests/gst/follow_flight.py too, through a python3 that has
# gi: the first on PATH, else the system's (python3-gi installs there, and a
# pyenv or venv python3 first on PATH does not see it).
if get_option('b_sanitize') == 'none'
  python_gi = ''
  if meta_gir_built
    pymod = import('python')
    foreach name : ['python3', '/usr/bin/python3']
      py = pymod.find_installation(name, modules: ['gi'], required: false)
      if python_gi == '' and py.found()
        python_gi = py.full_path()
      endif
    endforeach
  endif
  test('install', find_program('bash'),
    args: [meson.current_source_dir() / 'install_test.sh', meson.project_build_root(), plugins_install_dir,
           get_option('prefix'), get_option('libdir'), test_plugins_dir, get_option('gst-plugins-dir'),
           meta_gir_built.to_string(), python_gi],
    timeout: 120, depends: [gst_plugin, render_flight, metrics_tool])
endif

# The soak: 10,000 rendered frames with memory sampled through the run
# (docs/reliability.md has its figures, pipelines/soak.sh makes them).
soak = executable('aeromosaic-soak', 'soak.cpp',
  dependencies: [aeromosaic_sim_dep, gst_dep, gst_app_dep],
  link_language: 'cpp')
if get_option('b_sanitize') == 'none'
  test('soak', soak, args: ['--frames', '10000', '--out', meson.current_build_dir() / 'soak-output'],
    env: gst_env, suite: 'soak', timeout: 1800, depends: gst_plugin)
endif
