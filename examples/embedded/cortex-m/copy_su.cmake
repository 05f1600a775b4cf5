# gcc -fstack-usage writes <object without .o>.su beside the object: copy it to OUT.
string(REGEX REPLACE "\\.o(bj)?$" ".su" su "${OBJ}")
configure_file("${su}" "${OUT}" COPYONLY)
