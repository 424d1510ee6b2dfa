// Runs a command and prints its wall time (s) and peak resident memory (KiB)
// from wait4's rusage: "wall_s=0.512 max_rss_kib=61234 status=0". Used by
// scripts/bench.sh, so that the table needs no /usr/bin/time.
//
// The command is started with posix_spawnp (glibc: clone with CLONE_VM and
// CLONE_VFORK), so the time is the command's own — exec, run, exit — and not
// the copy of this launcher's page tables that fork() would add: on the
// project's VMs fork() costs 0.5-0.9 ms even from a small C program, more
// from a shell (docs/PERFORMANCE.md#reproduce).
//
//   measure_process [--fork] command [args...]
//
// --fork starts the command with fork() and execvp() instead, as a shell
// does, to show what such a launcher adds. The launcher is linked statically
// and without the C++ library, since its resident memory becomes the floor of
// the child's peak: exec records the memory of the address space it replaces.
#include <spawn.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdio>
#include <cstring>
#include <ctime>

extern char** environ;

int main(int argc, char** argv) {
  int first = 1;
  const bool use_fork = argc > 1 && std::strcmp(argv[1], "--fork") == 0;
  if (use_fork) ++first;
  if (argc <= first) {
    std::fprintf(stderr, "usage: measure_process [--fork] command [args...]\n");
    return 2;
  }
  char** command = argv + first;
  timespec start{}, end{};
  clock_gettime(CLOCK_MONOTONIC, &start);
  pid_t child = -1;
  if (use_fork) {
    child = fork();
    if (child < 0) {
      std::perror("measure_process: fork");
      return 2;
    }
    if (child == 0) {
      execvp(command[0], command);
      std::perror("measure_process: exec");
      _exit(127);
    }
  } else {
    const int error = posix_spawnp(&child, command[0], nullptr, nullptr, command, environ);
    if (error != 0) {
      std::fprintf(stderr, "measure_process: cannot run %s: %s\n", command[0],
                   std::strerror(error));
      return 2;
    }
  }
  int status = 0;
  rusage usage{};
  if (wait4(child, &status, 0, &usage) < 0) {
    std::perror("measure_process: wait4");
    return 2;
  }
  clock_gettime(CLOCK_MONOTONIC, &end);
  const double wall =
      static_cast<double>(end.tv_sec - start.tv_sec) + 1e-9 * (end.tv_nsec - start.tv_nsec);
  std::printf("wall_s=%.6f max_rss_kib=%ld status=%d\n", wall, usage.ru_maxrss,
              WIFEXITED(status) ? WEXITSTATUS(status) : -1);
  return 0;
}
