# Cortex-M4F bare metal (arm-none-eabi, Thumb-2, FPv4-SP-D16, hard float) for the generated TPM
# firmware (tpmgen 0.1.0). Do not edit.
#   cmake -S . -B build-m4f -DCMAKE_TOOLCHAIN_FILE=toolchains/cortex-m4f.cmake \
#         -DTPM_PRECISIONS=float
# The FPU is single precision: build the float firmware; double would go through libgcc's
# software floating point (__aeabi_d*).
set(CMAKE_SYSTEM_NAME Generic)
set(CMAKE_SYSTEM_PROCESSOR arm)
if(NOT DEFINED TPM_CROSS_PREFIX)
  set(TPM_CROSS_PREFIX "arm-none-eabi-")
endif()
set(CMAKE_C_COMPILER "${TPM_CROSS_PREFIX}gcc")
set(CMAKE_AR "${TPM_CROSS_PREFIX}ar" CACHE FILEPATH "archiver")
set(CMAKE_RANLIB "${TPM_CROSS_PREFIX}ranlib" CACHE FILEPATH "ranlib")
# No executable can be linked without a startup file and a linker script: test the compiler
# on a static library.
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_C_FLAGS_INIT "-mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard")
string(APPEND CMAKE_C_FLAGS_INIT " -ffp-contract=off -ffunction-sections -fdata-sections")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-Wl,--gc-sections")
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
# The MPS2-AN386 board (Cortex-M4) in QEMU, semihosting for stdin, stdout and the exit code.
set(CMAKE_CROSSCOMPILING_EMULATOR
    qemu-system-arm
    -M
    mps2-an386
    -nographic
    -monitor
    none
    -serial
    none
    -semihosting-config
    enable=on,target=native
    -kernel
)
