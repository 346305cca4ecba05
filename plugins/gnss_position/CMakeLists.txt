# The example modality plugin: GNSS fixes -> position constraints (see docs/plugins.md).
# A modality is this: a folder under plugins/, one mozard_add_plugin() call, a YAML block.
mozard_add_plugin(NAME gnss_position SOURCES gnss_position.cpp)
