# Fuzz targets for every file the project reads that a user supplies: JSON
# (the parser all readers share), trajectories and ground-truth CSV.
# Default builds replay the corpus as regression tests; -Dfuzzing=enabled
# (with clang) builds libFuzzer binaries whose tests fuzz for fuzz-seconds
# each, starting from the corpus (tests/run.sh does this).
fuzz_targets = {
  'json': 'fuzz_json.cpp',
  'trajectory': 'fuzz_trajectory.cpp',
  'truth': 'fuzz_truth_csv.cpp',
}
foreach name, src : fuzz_targets
  corpus = meson.current_source_dir() / 'corpus' / name
  if fuzzing
    exe = executable('fuzz-' + name, src,
      dependencies: aeromosaic_sim_dep,
      cpp_args: ['-fsanitize=fuzzer'],
      link_args: ['-fsanitize=fuzzer'],
      link_language: 'cpp')
    # New inputs go to the build folder, never into the source corpus.
    work = meson.current_build_dir() / 'corpus-' + name
    test('fuzz-' + name, find_program('run_fuzzer.sh'),
      args: [exe, work, corpus, get_option('fuzz-seconds').to_string()],
      suite: 'fuzz', timeout: get_option('fuzz-seconds') * 3 + 120)
  else
    exe = executable('replay-' + name, src, 'replay.cpp',
      dependencies: aeromosaic_sim_dep,
      link_language: 'cpp')
    test('fuzz-replay-' + name, exe, args: [corpus], suite: 'fuzz-replay')
  endif
endforeach
