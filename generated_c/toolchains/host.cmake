# Host toolchain of the generated TPM firmware (tpmgen 0.1.0). Do not edit.
# The machine's own compiler (CC or cc); only the flags of the firmware's numerical contract.
#   cmake -S . -B build -DCMAKE_TOOLCHAIN_FILE=toolchains/host.cmake
set(CMAKE_C_FLAGS_INIT "-ffp-contract=off")
