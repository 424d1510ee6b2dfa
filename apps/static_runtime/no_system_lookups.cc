// Two glibc functions that a static program should not reach, answered
// without it (the programs link with -Wl,--wrap=getpwuid_r,--wrap=dlopen:
// cmake/StaticPrograms.cmake).
//
// getpwuid_r: glog looks up the user's name in the password database at
// start-up when USER is unset, for the names of log files, which the programs
// never write (they log to stderr). In a static program glibc's name services
// can only work by loading the system's shared NSS modules (sssd, LDAP) into
// it, and the lookup cost 0.3 ms of a 10 ms run. "No such user" makes glog
// call the user uid<N>.
//
// dlopen: libgomp loads its OpenMP offloading plugins with it, on the first
// target region, which nothing in the programs has. A static program loads no
// code at run time.
#include <dlfcn.h>
#include <pwd.h>
#include <sys/types.h>

#include <cerrno>

extern "C" {

int __wrap_getpwuid_r(uid_t, passwd*, char*, size_t, passwd** result) {
  *result = nullptr;
  return 0;  // no entry (POSIX: 0 with a null result)
}

void* __wrap_dlopen(const char*, int) {
  errno = ENOSYS;
  return nullptr;
}

}  // extern "C"
