# bench_curb_detector: the curb detector's time per scan and its score on the labelled real scans,
# method lines (ours) beside method step (the previous detector, the baseline), same scans.
add_executable(bench_curb_detector curb_detector_bench.cpp)
target_link_libraries(bench_curb_detector PRIVATE mozard_curbstones_core fmt::fmt)
target_compile_definitions(bench_curb_detector PRIVATE
  MOZARD_SHARED_DIR="${MOZARD_SHARED_DIR}"
  MOZARD_CURB_LABELS="${PROJECT_SOURCE_DIR}/plugins/curbstones/tests/data/curb_labels.csv")
mozard_target_warnings(bench_curb_detector)
