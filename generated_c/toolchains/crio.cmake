# NI Linux Real-Time ARM (CompactRIO cRIO-906x, Zynq-7000 Cortex-A9) for the generated TPM
# firmware (tpmgen 0.1.0). Do not edit.
#   cmake -S . -B build-crio -DCMAKE_TOOLCHAIN_FILE=toolchains/crio.cmake
# The target's userland is arm-linux-gnueabi with VFPv3 and the softfp calling convention.
# Debian's cross compiler (gcc-arm-linux-gnueabi) is the default; NI's own GNU toolchain works
# too: -DTPM_CROSS_PREFIX=arm-nilrt-linux-gnueabi- (and its sysroot in CMAKE_SYSROOT).
# Executables are linked statically, so they run on any glibc the controller has.
set(CMAKE_SYSTEM_NAME Linux)
set(CMAKE_SYSTEM_PROCESSOR armv7-a)
if(NOT DEFINED TPM_CROSS_PREFIX)
  set(TPM_CROSS_PREFIX "arm-linux-gnueabi-")
endif()
set(CMAKE_C_COMPILER "${TPM_CROSS_PREFIX}gcc")
set(CMAKE_AR "${TPM_CROSS_PREFIX}ar" CACHE FILEPATH "archiver")
set(CMAKE_RANLIB "${TPM_CROSS_PREFIX}ranlib" CACHE FILEPATH "ranlib")
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-a9 -mfpu=vfpv3 -mfloat-abi=softfp -ffp-contract=off")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-static")
if(NOT CMAKE_SYSROOT AND EXISTS "/usr/arm-linux-gnueabi")
  set(CMAKE_FIND_ROOT_PATH "/usr/arm-linux-gnueabi")
endif()
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
# Lets ctest and add_custom_command run target executables on the build machine.
set(CMAKE_CROSSCOMPILING_EMULATOR qemu-arm;-cpu;cortex-a9;-L;/usr/arm-linux-gnueabi)
