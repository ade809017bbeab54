# The seed paper's hash tables on flat arrays, the matchers behind one interface.
engine_sources += files('hash_tables.cpp', 'matcher.cpp')
