# The Python client (client/python/tether) with its message stubs generated from proto/ at
# build time (protoc's Python output and grpc_python_plugin): build/python, for PYTHONPATH.
find_program(TETHER_GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
set(python_out ${CMAKE_BINARY_DIR}/python)
set(python_outputs)
foreach(proto common pose_graph frontend)
  set(stub ${python_out}/tether/v1/${proto}_pb2.py ${python_out}/tether/v1/${proto}_pb2_grpc.py)
  add_custom_command(
    OUTPUT ${stub}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${python_out}
    COMMAND protobuf::protoc --proto_path=${PROJECT_SOURCE_DIR}/proto --python_out=${python_out}
            --grpc_python_out=${python_out} --plugin=protoc-gen-grpc_python=${TETHER_GRPC_PYTHON_PLUGIN}
            tether/v1/${proto}.proto
    DEPENDS ${PROJECT_SOURCE_DIR}/proto/tether/v1/${proto}.proto protobuf::protoc
    COMMENT "Python stubs of ${proto}.proto")
  list(APPEND python_outputs ${stub})
endforeach()
add_custom_command(
  OUTPUT ${python_out}/tether/__init__.py ${python_out}/tether/v1/__init__.py
  COMMAND ${CMAKE_COMMAND} -E copy ${CMAKE_CURRENT_SOURCE_DIR}/tether/__init__.py ${python_out}/tether/__init__.py
  COMMAND ${CMAKE_COMMAND} -E touch ${python_out}/tether/v1/__init__.py
  DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tether/__init__.py
  COMMENT "Python client package")
add_custom_target(tether_python ALL DEPENDS ${python_outputs} ${python_out}/tether/__init__.py)
