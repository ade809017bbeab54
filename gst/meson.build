# GStreamer glue: the meta library (installed, C-callable) and the plugin.
gst_dep = dependency('gstreamer-1.0', version: '>= 1.22', required: true)
gst_base_dep = dependency('gstreamer-base-1.0', version: '>= 1.22')
gst_video_dep = dependency('gstreamer-video-1.0', version: '>= 1.22')

# libm: gst_aero_keypoint_scale_size's sqrt.
libm_dep = meson.get_compiler('c').find_library('m', required: false)
meta_lib = library('gstaeromosaicmeta-1.0', 'meta/aeromosaicmeta.c',
  dependencies: [gst_dep, gst_video_dep, libm_dep],
  version: '0.1.0',
  install: true)
install_headers('meta/aeromosaicmeta.h', subdir: 'gstreamer-1.0/gst/aeromosaic')
meta_dep = declare_dependency(link_with: meta_lib, include_directories: include_directories('.'),
  dependencies: [gst_dep, gst_video_dep])
pkg = import('pkgconfig')
pkg.generate(meta_lib,
  name: 'gstreamer-aeromosaic-meta-1.0',
  description: 'gst-aeromosaic buffer metas: ORB features and frame transforms',
  subdirs: 'gstreamer-1.0',
  requires: ['gstreamer-1.0', 'gstreamer-video-1.0'])

# GObject introspection of the meta library, GstAeromosaic-1.0 (the .gir
# under datadir/gir-1.0, the .typelib under libdir/girepository-1.0): what
# lets Python and other bindings read the metas (tests/gst/follow_flight.py).
# Not in sanitizer builds by default: the scanner runs a program linked to the
# instrumented library.
introspection = get_option('introspection').disable_auto_if(get_option('b_sanitize') != 'none')
gir_dep = dependency('gobject-introspection-1.0', required: introspection)
gir_scanner = find_program('g-ir-scanner', required: introspection)
meta_gir_built = gir_dep.found() and gir_scanner.found()
if meta_gir_built
  import('gnome').generate_gir(meta_lib,
    sources: files('meta/aeromosaicmeta.h', 'meta/aeromosaicmeta.c'),
    namespace: 'GstAeromosaic',
    nsversion: '1.0',
    identifier_prefix: 'Gst',
    symbol_prefix: 'gst',
    includes: ['Gst-1.0', 'GstVideo-1.0'],
    header: 'gst/aeromosaic/aeromosaicmeta.h',
    export_packages: 'gstreamer-aeromosaic-meta-1.0',
    dependencies: [gst_dep, gst_video_dep],
    # The scanner's dump program calls the *_get_type functions, and
    # registering a meta API needs GStreamer initialised (as
    # gst-plugins-base's own .gir files do), with no plugins loaded.
    extra_args: ['--add-init-section=extern void gst_init(gint*,gchar**);' +
      'g_setenv("GST_REGISTRY_1_0", "@0@", TRUE);'.format(meson.current_build_dir() / 'gir-registry.bin') +
      'g_setenv("GST_PLUGIN_PATH_1_0", "", TRUE);g_setenv("GST_PLUGIN_SYSTEM_PATH_1_0", "", TRUE);' +
      'gst_init(NULL,NULL);'],
    fatal_warnings: get_option('werror'),
    install: true)
endif

# video/x-raw(memory:CUDAMemory) input through GstCuda, in CUDA builds where
# gst-plugins-bad's CUDA library (libgstreamer-plugins-bad1.0-dev) is present.
plugin_args = ['-DAEROMOSAIC_VERSION="@0@"'.format(meson.project_version()), '-DPACKAGE="gst-aeromosaic"']
gst_cuda_dep = dependency('', required: false)
if cuda_enabled and cuda_toolkit_include != ''
  gst_cuda_lib_dep = dependency('gstreamer-cuda-1.0', version: '>= 1.22', required: false)
  if gst_cuda_lib_dep.found()
    # Its headers include the toolkit's cuda.h and warn unless the unstable
    # API is asked for by name.
    gst_cuda_dep = declare_dependency(dependencies: gst_cuda_lib_dep,
      compile_args: ['-DAEROMOSAIC_HAVE_GSTCUDA', '-DGST_USE_UNSTABLE_API', '-isystem', cuda_toolkit_include])
  endif
endif

# The frame converter is also tested on its own (tests/gst/frameconvert_test.cpp).
frameconvert_src = files('common/frameconvert.cpp')
gst_common_inc = include_directories('common')

# Installed under the prefix as upstream plugins are, in LIBDIR/gstreamer-1.0:
# GStreamer's own folder for a /usr prefix, one for GST_PLUGIN_PATH for any
# other (-Dgst-plugins-dir puts it elsewhere). The run path is relative
# ($ORIGIN), to the meta library in the same prefix: no absolute path in the
# binary, and an installed tree that works wherever it is moved.
plugins_install_dir = get_option('gst-plugins-dir')
if plugins_install_dir == ''
  plugins_install_dir = get_option('libdir') / 'gstreamer-1.0'
endif
plugin_rpath = run_command(import('python').find_installation(), '-c',
  'import os, sys; print(os.path.relpath(sys.argv[1], sys.argv[2]))',
  get_option('prefix') / get_option('libdir'), get_option('prefix') / plugins_install_dir,
  check: true).stdout().strip()
gst_plugin = shared_library('gstaeromosaic',
  'plugin.cpp',
  'common/aeroenums.cpp',
  'common/deviceframemeta.cpp',
  'common/featuresmeta.cpp',
  frameconvert_src,
  'common/pinnedallocator.cpp',
  'orbextract/gstorbextract.cpp',
  'hashmatch/gsthashmatch.cpp',
  'mosaicstitch/gstmosaicstitch.cpp',
  cpp_args: plugin_args,
  dependencies: [aeromosaic_dep, meta_dep, gst_base_dep, gst_cuda_dep],
  link_language: 'cpp',
  install: true,
  install_dir: plugins_install_dir,
  install_rpath: '$ORIGIN' / plugin_rpath)
gst_plugin_built = true
plugin_dir = meson.current_build_dir()
