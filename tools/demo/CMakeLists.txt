# `mozard demo`: the multi-session experiment on the synthetic city (the README's main job).
mozard_add_command(NAME demo
  SOURCES demo.cpp report.cpp pipeline.cpp sweep.cpp demo_command.cpp
  LIBS mozard::sim mozard::eval mozard::server mozard::mapdb_import nlohmann_json::nlohmann_json spdlog::spdlog)
# The demo builds maps with the modality plugins and replays with them.
