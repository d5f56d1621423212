# DDS topic types (idl/msg) and the map file schema (idl/map).
add_subdirectory(msg)
add_subdirectory(map)
