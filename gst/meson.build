gst_plugin_built = false
