# A C++ Gauss-Newton (Eigen, header-only) as a WASI command module for
# mapbench's code suites. Needs Debian's clang, lld, wasi-libc,
# libc++-dev-wasm32, libclang-rt-dev-wasm32 and libeigen3-dev.
#
#   make                 -> gauss-newton.wasm
#   make OUT=dir/x.wasm  -> elsewhere
#
# WASI has no exceptions and no threads: -fno-exceptions, and nothing that
# starts a thread (Eigen without OpenMP is single-threaded).
# make's own CXX is g++, which has no wasm32 target: clang++ unless told.
WASI_CXX ?= clang++
OUT ?= gauss-newton.wasm
EIGEN ?= /usr/include/eigen3
CXXFLAGS ?= -O2 -DNDEBUG
WASI_FLAGS = --target=wasm32-wasi --sysroot=/usr -fno-exceptions -std=c++17 -I$(EIGEN)

$(OUT): gauss_newton.cpp
	$(WASI_CXX) $(WASI_FLAGS) $(CXXFLAGS) -o $@ gauss_newton.cpp

clean:
	rm -f gauss-newton.wasm

.PHONY: clean
