# The compiled part of openmm-fibre: an OpenMM plugin built against the pip-installed OpenMM
# wheel (its headers, libOpenMM.so and the OpenCL plugin ship in site-packages/OpenMM.libs).
cmake_minimum_required(VERSION 3.18)
project(openmm_fibre_plugin LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
    set(CMAKE_BUILD_TYPE Release)
endif()

find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import os, openmm.version as v; print(os.path.dirname(v.openmm_library_path))"
    OUTPUT_VARIABLE OPENMM_DIR OUTPUT_STRIP_TRAILING_WHITESPACE RESULT_VARIABLE found)
if(NOT found EQUAL 0 OR NOT EXISTS "${OPENMM_DIR}/include/OpenMM.h")
    message(FATAL_ERROR "openmm-fibre: OpenMM (the PyPI wheel, with its headers) must be installed to build the plugin")
endif()
message(STATUS "OpenMM from ${OPENMM_DIR}")
set(OPENMM_INCLUDE "${OPENMM_DIR}/include")
find_library(OPENMM_LIB OpenMM PATHS "${OPENMM_DIR}/lib" NO_DEFAULT_PATH REQUIRED)
find_library(OPENMM_OPENCL_LIB OpenMMOpenCL PATHS "${OPENMM_DIR}/lib/plugins" NO_DEFAULT_PATH)
# OpenMM's CUDA platform comes from the wheel openmm-cuda-12 (pip install "openmm[cuda12]"); a
# copy elsewhere can be named with -DOPENMM_CUDA_LIB=/path/libOpenMMCUDA.so.
find_library(OPENMM_CUDA_LIB OpenMMCUDA PATHS "${OPENMM_DIR}/lib/plugins" NO_DEFAULT_PATH)

set(DEST openmm_fibre_plugin)
# Installed in site-packages/openmm_fibre_plugin, beside site-packages/OpenMM.libs.
set(RPATH "$ORIGIN;$ORIGIN/../OpenMM.libs/lib;$ORIGIN/../OpenMM.libs/lib/plugins")

add_library(FibrePlugin SHARED plugin/api/FibreLubricationForce.cpp plugin/api/FibreWakeForce.cpp
            plugin/api/FibreStokesIntegrator.cpp plugin/api/FibreChainIntegrator.cpp
            plugin/api/FibreSerialization.cpp)
target_include_directories(FibrePlugin PUBLIC plugin/api "${OPENMM_INCLUDE}")
target_link_libraries(FibrePlugin PUBLIC "${OPENMM_LIB}")

add_library(FibrePluginReference SHARED plugin/reference/ReferenceFibreKernels.cpp plugin/reference/ReferenceFibreStokesKernel.cpp
            plugin/reference/ReferenceFibreChainKernel.cpp plugin/reference/ChainJoints.cpp)
target_link_libraries(FibrePluginReference PRIVATE FibrePlugin)
set(KERNEL_LIBS FibrePluginReference)

find_path(CL_HEADERS CL/cl.h)
if(OPENMM_OPENCL_LIB AND CL_HEADERS)
    add_library(FibrePluginOpenCL SHARED plugin/common/CommonFibreKernels.cpp plugin/common/CommonFibreStokesKernel.cpp)
    target_include_directories(FibrePluginOpenCL PRIVATE "${CL_HEADERS}")
    target_link_libraries(FibrePluginOpenCL PRIVATE FibrePlugin "${OPENMM_OPENCL_LIB}")
    list(APPEND KERNEL_LIBS FibrePluginOpenCL)
else()
    message(WARNING "openmm-fibre: OpenCL headers (Debian: opencl-headers) or OpenMM's OpenCL plugin not found; "
                    "the plugin is built for Reference and CPU only")
endif()

# The same common-compute kernels for CUDA: they need OpenMM's CUDA platform and the CUDA driver
# API header (cuda.h, from a CUDA toolkit); nothing calls the driver directly.
# (the wheel's own dependency nvidia-cuda-runtime-cu12 ships cuda.h in site-packages/nvidia/cuda_runtime)
execute_process(
    COMMAND "${Python_EXECUTABLE}" -c "import importlib.util as u; s = u.find_spec('nvidia.cuda_runtime'); print(list(s.submodule_search_locations)[0] + '/include' if s else '')"
    OUTPUT_VARIABLE CUDA_WHEEL_INCLUDE OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET)
find_path(CUDA_HEADERS cuda.h PATHS "${CUDA_WHEEL_INCLUDE}" /usr/local/cuda/include ENV CUDA_HOME PATH_SUFFIXES include)
if(OPENMM_CUDA_LIB AND CUDA_HEADERS)
    add_library(FibrePluginCUDA SHARED plugin/common/CommonFibreKernels.cpp plugin/common/CommonFibreStokesKernel.cpp)
    target_compile_definitions(FibrePluginCUDA PRIVATE FIBRE_CUDA)
    target_include_directories(FibrePluginCUDA PRIVATE "${CUDA_HEADERS}")
    target_link_libraries(FibrePluginCUDA PRIVATE FibrePlugin "${OPENMM_CUDA_LIB}")
    list(APPEND KERNEL_LIBS FibrePluginCUDA)
    message(STATUS "openmm-fibre: CUDA kernels with ${OPENMM_CUDA_LIB}")
else()
    message(STATUS "openmm-fibre: no CUDA kernels (OpenMM's CUDA platform or cuda.h not found)")
endif()

# Python bindings through SWIG, importing OpenMM's own interface so the force is an openmm.Force.
find_program(SWIG_EXECUTABLE NAMES swig REQUIRED)
set(SWIG_OUT "${CMAKE_CURRENT_BINARY_DIR}/swig")
file(MAKE_DIRECTORY "${SWIG_OUT}")
add_custom_command(
    OUTPUT "${SWIG_OUT}/fibre_wrap.cxx" "${SWIG_OUT}/fibre.py"
    COMMAND "${SWIG_EXECUTABLE}" -python -c++ -I${OPENMM_INCLUDE} -I${CMAKE_CURRENT_SOURCE_DIR}/plugin/api
            -outdir "${SWIG_OUT}" -o "${SWIG_OUT}/fibre_wrap.cxx" "${CMAKE_CURRENT_SOURCE_DIR}/plugin/python/fibre.i"
    DEPENDS plugin/python/fibre.i plugin/api/FibreLubricationForce.h plugin/api/FibreWakeForce.h
            plugin/api/FibreStokesIntegrator.h plugin/api/FibreChainIntegrator.h)
Python_add_library(_fibre MODULE WITH_SOABI "${SWIG_OUT}/fibre_wrap.cxx")
target_link_libraries(_fibre PRIVATE FibrePlugin)

set_target_properties(FibrePlugin ${KERNEL_LIBS} _fibre PROPERTIES INSTALL_RPATH "${RPATH}" BUILD_WITH_INSTALL_RPATH OFF)
install(TARGETS FibrePlugin ${KERNEL_LIBS} _fibre LIBRARY DESTINATION ${DEST})
install(FILES plugin/python/__init__.py "${SWIG_OUT}/fibre.py" DESTINATION ${DEST})
