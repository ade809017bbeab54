# The tiled canvas (spill, levels, warp, blend) and the mosaic of segments.
engine_sources += files('canvas.cpp', 'exposure.cpp', 'mosaic.cpp')
