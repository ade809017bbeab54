# Rendered flights with exact ground truth and the accuracy metrics that
# score a trajectory: evaluation code, linked by the tests and tools only,
# never by the plugin.
aeromosaic_sim_lib = static_library('aeromosaic-sim', files('fidelity.cpp', 'flight.cpp', 'metrics.cpp'),
  dependencies: aeromosaic_dep,
  pic: true)
aeromosaic_sim_dep = declare_dependency(link_with: aeromosaic_sim_lib, dependencies: aeromosaic_dep)
