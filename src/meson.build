# The engine: plain C++17, no GLib or GStreamer (no gst dependency here, so
# the rule holds by construction).
engine_sources = files(
  'backend.cpp',
  'canvas.cpp',
  'estimate.cpp',
  'orb.cpp',
  'parallel.cpp',
  'orb_portable.cpp',
  'orb_select.cpp',
  'flight.cpp',
  'hash_tables.cpp',
  'json.cpp',
  'metrics.cpp',
  'matcher.cpp',
  'mosaic.cpp',
  'tracker.cpp',
  'trajectory.cpp',
)

engine_args = []
if host_machine.cpu_family() == 'x86_64' and cxx.has_argument('-mpopcnt')
  # Hamming distance is popcount; every x86-64 CPU since 2008 has it.
  engine_args += '-mpopcnt'
endif

engine_deps = [opencv_dep, eigen_dep, threads_dep]
engine_link = []
if cuda_enabled
  engine_args += '-DAEROMOSAIC_HAVE_CUDA'
  engine_sources += files('cuda_matcher.cpp', 'cuda_orb.cpp', 'cuda_ransac.cpp')
  engine_link += aeromosaic_cuda_lib
  engine_deps += cuda_rt_dep
endif

aeromosaic_lib = static_library('aeromosaic', engine_sources,
  cpp_args: engine_args,
  dependencies: engine_deps,
  link_with: engine_link,
  include_directories: cuda_inc,
  pic: true)

aeromosaic_dep = declare_dependency(
  link_with: aeromosaic_lib,
  include_directories: [include_directories('.'), cuda_inc],
  dependencies: engine_deps,
  compile_args: engine_args)

metrics_tool = executable('aeromosaic-metrics', 'tools/metrics.cpp',
  dependencies: aeromosaic_dep,
  link_language: 'cpp',
  install: true)

render_flight = executable('aeromosaic-render-flight', 'tools/render_flight.cpp',
  dependencies: aeromosaic_dep,
  link_language: 'cpp',
  install: true)

if not get_option('benchmarks').disabled()
  foreach bench : [['aeromosaic-bench-matcher', 'tools/bench_matcher.cpp'],
                   ['aeromosaic-bench-registration', 'tools/bench_registration.cpp'],
                   ['aeromosaic-bench', 'tools/bench_table.cpp'],
                   ['aeromosaic-bench-stitch', 'tools/bench_stitch.cpp']]
    executable(bench[0], bench[1],
      dependencies: aeromosaic_dep,
      link_language: 'cpp')
  endforeach
endif
