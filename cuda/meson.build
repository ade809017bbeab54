# CUDA backends: kernels in a static library; the host header exposes no CUDA
# types, so the engine and the elements build with the host compiler alone.
cuda_inc = include_directories('.')
if not cuda_enabled
  subdir_done()
endif

nvcc_args = get_option('cuda-arch').split() + ['-std=c++17', '--expt-relaxed-constexpr',
  '-Xcompiler=-fPIC']
aeromosaic_cuda_lib = static_library('aeromosaic-cuda',
  files('device.cu', 'hash_matcher.cu'),
  cuda_args: nvcc_args,
  include_directories: include_directories('../src'),
  pic: true)

# The host compiler links (link_language: 'cpp' on consumers), so the static
# CUDA runtime comes in as a library of its own: the GPU host needs only the
# driver. It lives beside nvcc in the toolkit.
fs = import('fs')
cuda_root = fs.parent(fs.parent(find_program(meson.get_compiler('cuda').cmd_array()[0]).full_path()))
cudart = cxx.find_library('cudart_static',
  dirs: [cuda_root / 'lib64', cuda_root / 'targets' / 'x86_64-linux' / 'lib'])
cuda_rt_dep = declare_dependency(dependencies: [cudart, cxx.find_library('dl'), cxx.find_library('rt'), threads_dep])
