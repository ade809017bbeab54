# Programs: the flight renderer and the trajectory scorer (installed), and
# the benchmarks (not part of the tests).
metrics_tool = executable('aeromosaic-metrics', 'metrics.cpp',
  dependencies: aeromosaic_sim_dep,
  link_language: 'cpp',
  install: true)

render_flight = executable('aeromosaic-render-flight', 'render_flight.cpp',
  dependencies: aeromosaic_sim_dep,
  link_language: 'cpp',
  install: true)

if not get_option('benchmarks').disabled()
  foreach bench : [['aeromosaic-bench-matcher', 'bench_matcher.cpp'],
                   ['aeromosaic-bench-registration', 'bench_registration.cpp'],
                   ['aeromosaic-bench', 'bench_table.cpp'],
                   ['aeromosaic-bench-stitch', 'bench_stitch.cpp']]
    executable(bench[0], bench[1],
      dependencies: aeromosaic_sim_dep,
      link_language: 'cpp')
  endforeach
endif
