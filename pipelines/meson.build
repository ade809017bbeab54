# The scripts in this folder run from the source tree; nothing to build.
