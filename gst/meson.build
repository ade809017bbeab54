# GStreamer glue: the meta library (installed, C-callable) and the plugin.
gst_dep = dependency('gstreamer-1.0', version: '>= 1.22', required: true)
gst_base_dep = dependency('gstreamer-base-1.0', version: '>= 1.22')
gst_video_dep = dependency('gstreamer-video-1.0', version: '>= 1.22')

meta_lib = library('gstaeromosaicmeta-1.0', 'meta/aeromosaicmeta.c',
  dependencies: [gst_dep, gst_video_dep],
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

plugins_install_dir = get_option('libdir') / 'gstreamer-1.0'
gst_plugin = shared_library('gstaeromosaic',
  'plugin.cpp',
  'common/aeroenums.cpp',
  'common/featuresmeta.cpp',
  'common/frameconvert.cpp',
  'orbextract/gstorbextract.cpp',
  'hashmatch/gsthashmatch.cpp',
  'mosaicstitch/gstmosaicstitch.cpp',
  cpp_args: ['-DAEROMOSAIC_VERSION="@0@"'.format(meson.project_version()), '-DPACKAGE="gst-aeromosaic"'],
  dependencies: [aeromosaic_dep, meta_dep, gst_base_dep],
  link_language: 'cpp',
  install: true,
  install_dir: plugins_install_dir)
gst_plugin_built = true
plugin_dir = meson.current_build_dir()
