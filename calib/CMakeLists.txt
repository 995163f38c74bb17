# Modules, in dependency order. Each folder is one library, eurocalib_<folder>.
# -DEUROCALIB_ONLY="core;io" configures a subset (for working on one module while others are
# mid-change); the Python extension needs every module and is skipped then.
set(EUROCALIB_MODULES core io camera targets imu spline synthetic solvers eval)
foreach(module ${EUROCALIB_MODULES})
  if(NOT EUROCALIB_ONLY OR module IN_LIST EUROCALIB_ONLY)
    add_subdirectory(${module})
  endif()
endforeach()
