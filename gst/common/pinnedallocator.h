/* A GstAllocator of page-locked host memory, which orbextract and
 * mosaicstitch offer upstream in their allocation answer when their work is
 * on CUDA: frames written there reach the device by direct DMA. */
#pragma once

#include <gst/gst.h>

#include "aeroenums.h"

G_BEGIN_DECLS

#define GST_TYPE_AERO_PINNED_ALLOCATOR (gst_aero_pinned_allocator_get_type())
G_DECLARE_FINAL_TYPE(GstAeroPinnedAllocator, gst_aero_pinned_allocator, GST, AERO_PINNED_ALLOCATOR, GstAllocator)

/* The process's one pinned allocator (a new reference), or NULL where CUDA
 * is not available. */
GstAllocator* gst_aero_pinned_allocator_get(void);

/* For an element whose `backend` resolves to CUDA, puts the pinned
 * allocator in an allocation answer where nothing better is there: no pool,
 * and no allocator or plain system memory as the first one (a pool or
 * allocator of downstream's own, a display sink's say, is left alone).
 * Returns whether it did. */
gboolean gst_aero_offer_pinned_memory(GstQuery* query, GstAeroBackend backend);

/* Whether the first structure of `caps` carries memory:CUDAMemory (always
 * FALSE in builds without GstCuda). */
gboolean gst_aero_caps_have_cuda_memory(GstCaps* caps);

G_END_DECLS
