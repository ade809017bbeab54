# The engine: plain C++17, no GLib or GStreamer (no gst dependency here, so
# the rule holds by construction). One folder per concern, each adding its
# sources to the one library:
#   core      backends, the thread pool, image views, atomic files
#   features  ORB extraction
#   matching  hash tables and matchers
#   geometry  RANSAC and the transform models
#   tracking  keyframes, registration, segments
#   mosaic    the tiled canvas and the mosaic
#   io        the trajectory format and JSON (nlohmann-json)
# sim/ (rendered flights, accuracy metrics) is a library of its own that
# only the tests and tools link; tools/ are the programs.
engine_sources = []
foreach concern : ['core', 'features', 'matching', 'geometry', 'tracking', 'mosaic', 'io']
  subdir(concern)
endforeach

engine_args = []
if host_machine.cpu_family() == 'x86_64' and cxx.has_argument('-mpopcnt')
  # Hamming distance is popcount; every x86-64 CPU since 2008 has it.
  engine_args += '-mpopcnt'
endif

engine_inc = include_directories('.')
engine_deps = [opencv_dep, eigen_dep, json_dep, threads_dep]
engine_link = []
if cuda_enabled
  engine_args += '-DAEROMOSAIC_HAVE_CUDA'
  engine_sources += cuda_host_sources
  engine_link += aeromosaic_cuda_lib
  engine_deps += cuda_rt_dep
endif

aeromosaic_lib = static_library('aeromosaic', engine_sources,
  cpp_args: engine_args,
  dependencies: engine_deps,
  link_with: engine_link,
  include_directories: [engine_inc, cuda_inc],
  pic: true)

aeromosaic_dep = declare_dependency(
  link_with: aeromosaic_lib,
  include_directories: [engine_inc, cuda_inc],
  dependencies: engine_deps,
  compile_args: engine_args)

subdir('sim')
subdir('tools')
