project('gst-aeromosaic', 'c', 'cpp',
  version: '0.1.0',
  license: 'LGPL-2.1-or-later',
  meson_version: '>= 1.0',
  default_options: ['cpp_std=c++17', 'c_std=gnu11', 'warning_level=2',
                    'buildtype=release', 'b_ndebug=if-release'])

cxx = meson.get_compiler('cpp')

# Fuzzing builds (tests/fuzz): libFuzzer comes with clang; the coverage
# instrumentation goes into all the code the fuzz targets reach.
fuzzing = get_option('fuzzing').enabled()
if fuzzing
  if cxx.get_id() != 'clang'
    error('fuzzing=enabled needs clang: CC=clang CXX=clang++ meson setup ...')
  endif
  add_project_arguments('-fsanitize=fuzzer-no-link', language: ['c', 'cpp'])
endif

opencv_dep = dependency('opencv4', version: '>= 4.5').as_system()
eigen_dep = dependency('eigen3', version: '>= 3.3').as_system()
# Header-only (nlohmann-json3-dev): the JSON the engine writes and reads (src/io).
json_dep = dependency('nlohmann_json', version: '>= 3.11').as_system()
threads_dep = dependency('threads')

# CUDA backends: kernels in a static library behind host headers without CUDA
# types (cuda/). The option string is passed to nvcc as it is, so the list of
# architectures is ours and not meson's tables (which predate CUDA 13).
cuda_enabled = false
if not get_option('cuda').disabled()
  cuda_enabled = add_languages('cuda', native: false, required: get_option('cuda'))
endif

subdir('cuda')
subdir('src')
subdir('gst')
subdir('tests')
subdir('pipelines')

summary({
  'CUDA backends': cuda_enabled,
  'CUDA architectures': cuda_enabled ? get_option('cuda-arch') : '-',
  'GStreamer plugin': gst_plugin_built,
  'CUDA memory input (GstCuda)': gst_cuda_dep.found(),
  'Meta library introspection (GstAeromosaic-1.0)': meta_gir_built,
  'Fuzzing': fuzzing,
}, section: 'gst-aeromosaic')
