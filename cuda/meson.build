# CUDA backends: kernels in a static library; the host header exposes no CUDA
# types, so the engine and the elements build with the host compiler alone.
cuda_inc = include_directories('.')
cuda_toolkit_include = ''
# The host side of each backend (the engine's interfaces over the kernels),
# compiled by the host compiler into the engine library.
cuda_host_sources = []
if not cuda_enabled
  subdir_done()
endif

# The host compiler links (link_language: 'cpp' on consumers), so the static
# CUDA runtime comes in as a library of its own: the GPU host needs only the
# driver. nvcc may be a wrapper script outside the toolkit (/usr/local/bin/nvcc),
# so the toolkit is looked for above nvcc, under $CUDA_PATH and /usr/local/cuda;
# without it an `auto` build goes on without the CUDA backends.
fs = import('fs')
nvcc_dir = fs.parent(find_program(meson.get_compiler('cuda').cmd_array()[0]).full_path())
cuda_roots = [fs.parent(nvcc_dir)]
env_cuda = run_command('sh', '-c', 'printf %s "${CUDA_PATH:-}"', check: false).stdout().strip()
if env_cuda != ''
  cuda_roots += env_cuda
endif
cuda_roots += '/usr/local/cuda'
cudart_dirs = []
foreach r : cuda_roots
  cudart_dirs += [r / 'lib64', r / 'targets' / 'x86_64-linux' / 'lib', r / 'lib']
endforeach
cudart = cxx.find_library('cudart_static', dirs: cudart_dirs, required: false)
if not cudart.found()
  if get_option('cuda').enabled()
    error('cuda=enabled but the static CUDA runtime (libcudart_static.a) was not found under ' + ', '.join(cuda_roots) + '; set CUDA_PATH to the toolkit')
  endif
  warning('nvcc works but libcudart_static.a was not found under ' + ', '.join(cuda_roots) + ': building without the CUDA backends (set CUDA_PATH to the toolkit)')
  cuda_enabled = false
  subdir_done()
endif
# The toolkit's headers, for host code that includes cuda.h (GstCuda's headers).
foreach r : cuda_roots
  if cuda_toolkit_include == '' and fs.exists(r / 'include' / 'cuda.h')
    cuda_toolkit_include = r / 'include'
  endif
endforeach
# -fmad=false: no fused multiply-adds, so the float steps of orb_core.h (the
# Harris measure, the pattern's rotation) round as on the host, and the device
# computes the CPU's very keypoints and descriptors.
nvcc_args = get_option('cuda-arch').split() + ['-std=c++17', '--expt-relaxed-constexpr',
  '-Xcompiler=-fPIC', '-fmad=false']
aeromosaic_cuda_lib = static_library('aeromosaic-cuda',
  files('device.cu', 'hash_matcher.cu', 'mosaic_tiles.cu', 'orb_extractor.cu', 'ransac.cu'),
  cuda_args: nvcc_args,
  include_directories: include_directories('../src'),
  pic: true)

cuda_host_sources = files('cuda_matcher.cpp', 'cuda_orb.cpp', 'cuda_ransac.cpp')

cuda_rt_dep = declare_dependency(dependencies: [cudart, cxx.find_library('dl'), cxx.find_library('rt'), threads_dep])
