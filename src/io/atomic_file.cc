#include "armcal/io/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>

#include "armcal/io/input_error.h"

namespace armcal::io {

// Writes content to a fresh temporary beside `path` and starts its writeback
// (so the files of a set reach the disk together); the caller syncs it.
AtomicOutputSet::Temporary AtomicOutputSet::WriteTemporary(const std::string& path,
                                                           const std::string& content) {
  std::string pattern = path + ".tmp.XXXXXX";
  std::vector<char> name(pattern.begin(), pattern.end());
  name.push_back('\0');
  const int fd = mkstemp(name.data());
  if (fd < 0) {
    throw InputError(path, std::string("cannot create the output file: ") + std::strerror(errno));
  }
  size_t written = 0;
  while (written < content.size()) {
    const ssize_t n = write(fd, content.data() + written, content.size() - written);
    if (n < 0) {
      if (errno == EINTR) continue;
      const int error = errno;
      close(fd);
      unlink(name.data());
      throw InputError(path, std::string("cannot write the output file: ") + std::strerror(error));
    }
    written += static_cast<size_t>(n);
  }
  fchmod(fd, 0644);
#ifdef SYNC_FILE_RANGE_WRITE
  sync_file_range(fd, 0, 0, SYNC_FILE_RANGE_WRITE);  // a hint; fsync decides
#endif
  return {path, std::string(name.data()), fd};
}

// Makes the temporary durable and closes it; throws naming its final path.
void AtomicOutputSet::SyncTemporary(Temporary& temporary) {
  const std::string& path = temporary.path;
  const bool ok = fsync(temporary.fd) == 0;
  const int error = errno;
  const bool closed = close(temporary.fd) == 0;
  temporary.fd = -1;
  if (!ok || !closed) {
    throw InputError(
        path, std::string("cannot write the output file: ") + std::strerror(ok ? errno : error));
  }
}

void WriteFileAtomically(const std::string& path, const std::string& content) {
  AtomicOutputSet set;
  set.Add(path, content);
  set.Commit();
}

AtomicOutputSet::~AtomicOutputSet() { Discard(); }

void AtomicOutputSet::Discard() {
  for (Temporary& t : temporaries_) {
    if (t.fd >= 0) close(t.fd);
    unlink(t.name.c_str());
  }
  temporaries_.clear();
}

namespace {

// The path with symbolic links and "." / ".." resolved as far as it exists.
std::filesystem::path Resolved(const std::string& path) {
  std::error_code error;
  const std::filesystem::path absolute = std::filesystem::absolute(path, error);
  if (error) return std::filesystem::path(path).lexically_normal();
  const std::filesystem::path resolved = std::filesystem::weakly_canonical(absolute, error);
  return error ? absolute.lexically_normal() : resolved;
}

}  // namespace

void AtomicOutputSet::Add(const std::string& path, const std::string& content) {
  // Two outputs of one set at one file: the later would silently replace
  // the earlier (--out and --report given the same name, say).
  for (const Temporary& t : temporaries_) {
    if (Resolved(t.path) == Resolved(path) || SameFile(t.path, path)) {
      throw InputError(path, "named for two outputs" +
                                 (t.path == path ? std::string() : " (also as " + t.path + ")") +
                                 ": give each output its own file");
    }
  }
  temporaries_.push_back(WriteTemporary(path, content));
}

void AtomicOutputSet::Commit() {
  // All temporaries were written (their writeback started) before any is
  // synced, so that the writes overlap; none is renamed before all are durable.
  try {
    for (Temporary& t : temporaries_) SyncTemporary(t);
  } catch (...) {
    Discard();
    throw;
  }
  for (size_t i = 0; i < temporaries_.size(); ++i) {
    const Temporary& t = temporaries_[i];
    if (std::rename(t.name.c_str(), t.path.c_str()) != 0) {
      const int error = errno;
      const std::string path = t.path;
      temporaries_.erase(temporaries_.begin(), temporaries_.begin() + i);
      Discard();
      throw InputError(
          path, std::string("cannot rename the output file into place: ") + std::strerror(error));
    }
  }
  temporaries_.clear();
}

bool SameFile(const std::string& a, const std::string& b) {
  struct stat sa, sb;
  if (stat(a.c_str(), &sa) != 0 || stat(b.c_str(), &sb) != 0) return false;
  return sa.st_dev == sb.st_dev && sa.st_ino == sb.st_ino;
}

void CreateDirectories(const std::string& dir) {
  std::error_code error;
  std::filesystem::create_directories(dir, error);
  if (error) {
    throw InputError(dir, "cannot create the output directory: " + error.message());
  }
  if (!std::filesystem::is_directory(dir)) {
    throw InputError(dir, "the output path exists and is not a directory");
  }
}

}  // namespace armcal::io
