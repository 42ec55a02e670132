#pragma once
/// @file
/// OpenMP parallel regions that run on one thread anyway, called without the OpenMP runtime's
/// team set-up (see serial_openmp.cpp for why and when).

namespace pliant {

/// Parallel regions of this process run directly on the calling thread so far, because they
/// would have had one thread (0 when the shortcut is not in place, e.g. a build without OpenMP).
long serial_openmp_regions();

/// Whether the shortcut is in place: this library's GOMP_parallel is the one the OpenMP code of
/// the process (CHOLMOD's and pliant's own) calls, and it found the runtime's to forward to.
bool serial_openmp_shortcut();

}  // namespace pliant
