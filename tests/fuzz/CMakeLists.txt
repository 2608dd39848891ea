# libFuzzer harnesses; built only with TETHER_FUZZ (clang). scripts/fuzz builds and runs them.
function(tether_fuzzer name)
  cmake_parse_arguments(ARG "" "" "LIBS" ${ARGN})
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARG_LIBS})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  target_include_directories(${name} PRIVATE ${PROJECT_SOURCE_DIR})
  tether_target_warnings(${name})
endfunction()

tether_fuzzer(g2o_reader_fuzz LIBS tether_graph)
tether_fuzzer(carmen_reader_fuzz LIBS tether_io)
tether_fuzzer(scan_decode_fuzz LIBS tether_scan_decode)
tether_fuzzer(request_validation_fuzz LIBS tether_wire tether_auth)
