# ORB: the stages as plain per-pixel functions (orb_core.h, shared with CUDA), the cv::ORB-based and the portable extractors.
engine_sources += files('orb.cpp', 'orb_portable.cpp', 'orb_select.cpp')
