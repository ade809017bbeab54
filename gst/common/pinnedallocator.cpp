#include "pinnedallocator.h"

#include <cstring>
#include <exception>

#include "core/backend.h"

#ifdef AEROMOSAIC_HAVE_GSTCUDA
#include <gst/cuda/gstcudamemory.h>
#endif

struct _GstAeroPinnedAllocator {
  GstAllocator parent;
};

GST_DEBUG_CATEGORY_STATIC(aero_pinned_debug);
#define GST_CAT_DEFAULT aero_pinned_debug

G_DEFINE_TYPE_WITH_CODE(GstAeroPinnedAllocator, gst_aero_pinned_allocator, GST_TYPE_ALLOCATOR,
                        GST_DEBUG_CATEGORY_INIT(aero_pinned_debug, "aeropinned", 0,
                                                "page-locked host memory for CUDA uploads"));

namespace {

void free_pinned(gpointer data) { aeromosaic::cuda_pinned_free(data); }

// System memory wrapped around a pinned block: GStreamer's own map, share
// and copy apply, and the block goes back to CUDA when the memory is freed.
GstMemory* alloc_pinned(GstAllocator*, gsize size, GstAllocationParams* params) {
  const gsize maxsize = params->prefix + size + params->padding;
  void* block = nullptr;
  try {
    block = aeromosaic::cuda_pinned_alloc(maxsize + params->align);
  } catch (const std::exception& e) {
    GST_WARNING("pinned allocation of %" G_GSIZE_FORMAT " bytes failed: %s", maxsize, e.what());
    return nullptr;
  }
  // cudaMallocHost's blocks are page aligned; `align` is a mask.
  guint8* data = static_cast<guint8*>(block);
  const gsize shift = (params->align + 1 - (reinterpret_cast<guintptr>(data) & params->align)) & params->align;
  data += shift;
  if (params->prefix && (params->flags & GST_MEMORY_FLAG_ZERO_PREFIXED)) std::memset(data, 0, params->prefix);
  if (params->padding && (params->flags & GST_MEMORY_FLAG_ZERO_PADDED))
    std::memset(data + params->prefix + size, 0, params->padding);
  return gst_memory_new_wrapped(params->flags, data, maxsize, params->prefix, size, block, free_pinned);
}

// Never called: the memories are the system allocator's (wrapped).
void free_memory(GstAllocator*, GstMemory*) {}

}  // namespace

static void gst_aero_pinned_allocator_class_init(GstAeroPinnedAllocatorClass* klass) {
  GstAllocatorClass* allocator_class = GST_ALLOCATOR_CLASS(klass);
  allocator_class->alloc = alloc_pinned;
  allocator_class->free = free_memory;
}

static void gst_aero_pinned_allocator_init(GstAeroPinnedAllocator*) {}

gboolean gst_aero_offer_pinned_memory(GstQuery* query, GstAeroBackend backend) {
  if (aeromosaic::resolve(gst_aero_backend_to_engine(backend)) != aeromosaic::Backend::Cuda ||
      gst_query_get_n_allocation_pools(query) > 0)
    return FALSE;
  GstAllocationParams params;
  gst_allocation_params_init(&params);
  const bool has_param = gst_query_get_n_allocation_params(query) > 0;
  if (has_param) {
    GstAllocator* proposed = nullptr;
    gst_query_parse_nth_allocation_param(query, 0, &proposed, &params);
    const bool system = !proposed || g_strcmp0(proposed->mem_type, GST_ALLOCATOR_SYSMEM) == 0;
    if (proposed) gst_object_unref(proposed);
    if (!system) return FALSE;
  }
  GstAllocator* pinned = gst_aero_pinned_allocator_get();
  if (!pinned) return FALSE;
  params.align = MAX(params.align, 63);
  if (has_param) gst_query_set_nth_allocation_param(query, 0, pinned, &params);
  else gst_query_add_allocation_param(query, pinned, &params);
  gst_object_unref(pinned);
  GST_DEBUG("proposing page-locked memory for the frames");
  return TRUE;
}

GstAllocator* gst_aero_pinned_allocator_get(void) {
  if (!aeromosaic::cuda_available()) return nullptr;
  static GstAllocator* allocator = nullptr;
  if (g_once_init_enter(&allocator)) {
    GstAllocator* a = GST_ALLOCATOR(g_object_new(GST_TYPE_AERO_PINNED_ALLOCATOR, nullptr));
    gst_object_ref_sink(a);
    GST_OBJECT_FLAG_SET(a, GST_OBJECT_FLAG_MAY_BE_LEAKED);
    g_once_init_leave(&allocator, a);
  }
  return GST_ALLOCATOR(gst_object_ref(allocator));
}

gboolean gst_aero_caps_have_cuda_memory(GstCaps* caps) {
#ifdef AEROMOSAIC_HAVE_GSTCUDA
  GstCapsFeatures* f = caps && gst_caps_get_size(caps) ? gst_caps_get_features(caps, 0) : nullptr;
  return f && gst_caps_features_contains(f, GST_CAPS_FEATURE_MEMORY_CUDA_MEMORY);
#else
  (void)caps;
  return FALSE;
#endif
}
