// Shared by the Ceres runners.
#pragma once

#include <cstdio>
#include <cstdlib>
#include <string>

#include <unistd.h>

// Debian's CHOLMOD (SuiteSparse 5.12) runs parts of its supernodal factorisation in
// OpenMP teams of a compiled-in 4 threads (num_threads clause), which neither
// OMP_NUM_THREADS nor omp_set_num_threads() limit; OMP_THREAD_LIMIT does, but libgomp
// reads it only at start-up. So set it to --threads and re-execute once.
inline void LimitOpenMpThreads(int threads, char** argv) {
  const std::string want = std::to_string(threads);
  const char* have = std::getenv("OMP_THREAD_LIMIT");
  if (have && want == have) return;
  setenv("OMP_THREAD_LIMIT", want.c_str(), 1);
  execv("/proc/self/exe", argv);
  std::perror("execv /proc/self/exe");  // carry on without the limit
}

