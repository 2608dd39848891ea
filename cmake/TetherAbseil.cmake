# Abseil, shared or static per executable.
#
# gRPC links Abseil's shared libraries, so a process holding gRPC must use those too (a second,
# static copy of Abseil's globals in one process breaks it). `tether` links no gRPC, and its
# start-up is part of every embedded command's time: Abseil's shared libraries are 20 of the 57
# it maps. Linked from libabsl-dev's static archives instead, `tether optimize` on CSAIL takes
# 16.0 ms against 17.3 ms (median of 31 runs, interleaved), 15.8 against 19.5 ms in another
# pair of `perf stat -r 25`; `tether --help` 6.5 -> 5.1 ms.
#
# Our targets link tether_absl_<component> in place of absl::<component>; an executable whose
# property TETHER_STATIC_ABSEIL is true gets the static archives, every other target the shared
# libraries. ($<TARGET_PROPERTY:prop> in a link interface is read on the target being linked.)

# Mirrors the imported Abseil target `target` (and everything it links) as a static twin
# tether_absl_static_<name>; sets <out_var> to the twin's name.
function(_tether_absl_static_twin target out_var)
  string(REPLACE "absl::" "tether_absl_static_" twin "${target}")
  set(${out_var} ${twin} PARENT_SCOPE)
  if(TARGET ${twin})
    return()
  endif()
  get_target_property(type ${target} TYPE)
  if(type STREQUAL "SHARED_LIBRARY")
    get_target_property(shared ${target} IMPORTED_LOCATION_NONE)
    if(NOT shared)
      get_target_property(shared ${target} IMPORTED_LOCATION)
    endif()
    string(REGEX REPLACE "\\.so(\\.[0-9.]+)?$" ".a" archive "${shared}")
    if(NOT EXISTS "${archive}")
      message(FATAL_ERROR "${target}: no static archive ${archive} beside ${shared} (libabsl-dev ships both)")
    endif()
    add_library(${twin} STATIC IMPORTED)
    set_target_properties(${twin} PROPERTIES IMPORTED_LOCATION "${archive}")
  else()
    add_library(${twin} INTERFACE IMPORTED)
  endif()
  foreach(property INTERFACE_INCLUDE_DIRECTORIES INTERFACE_COMPILE_DEFINITIONS INTERFACE_COMPILE_OPTIONS
                   INTERFACE_COMPILE_FEATURES)
    get_target_property(value ${target} ${property})
    if(value)
      set_target_properties(${twin} PROPERTIES ${property} "${value}")
    endif()
  endforeach()
  get_target_property(links ${target} INTERFACE_LINK_LIBRARIES)
  set(twin_links "")
  if(links)
    foreach(item IN LISTS links)
      if(item MATCHES "^absl::")
        _tether_absl_static_twin(${item} item_twin)
        list(APPEND twin_links ${item_twin})
      else()
        list(APPEND twin_links "${item}")
      endif()
    endforeach()
  endif()
  set_target_properties(${twin} PROPERTIES INTERFACE_LINK_LIBRARIES "${twin_links}")
endfunction()

foreach(component status statusor strings str_format)
  _tether_absl_static_twin(absl::${component} static_twin)
  add_library(tether_absl_${component} INTERFACE)
  target_link_libraries(tether_absl_${component}
                        INTERFACE "$<IF:$<BOOL:$<TARGET_PROPERTY:TETHER_STATIC_ABSEIL>>,${static_twin},absl::${component}>")
endforeach()
