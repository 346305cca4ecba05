// The plugin's entry point (mozard_add_plugin makes a built-in and a shared plugin from it).
#include "mozard/visual/visual_keypoints_plugin.h"

MOZARD_PLUGIN(mozard::visual::VisualKeypointsPlugin, visual_keypoints)
