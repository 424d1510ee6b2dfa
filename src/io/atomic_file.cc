#include "armcal/io/atomic_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>
#include <optional>
#include <utility>

#include "armcal/io/input_error.h"

namespace armcal::io {
namespace {

std::string Why(const char* what, int error) {
  return std::string(what) + ": " + std::strerror(error);
}

// A regular file's device and inode: the same pair is the same file,
// however its names are spelt.
using FileId = std::pair<dev_t, ino_t>;

std::optional<FileId> RegularFileId(const std::string& path) {
  struct stat status;
  if (stat(path.c_str(), &status) != 0 || !S_ISREG(status.st_mode)) return std::nullopt;
  return FileId(status.st_dev, status.st_ino);
}

// The name under which /proc shows this process's file descriptor `fd`.
std::string ProcFdPath(int fd) { return "/proc/self/fd/" + std::to_string(fd); }

// True for a symbolic link in /dev or /proc (/dev/stdout, /proc/self/fd/3):
// the system's names, never replaced even where they lead to a regular file
// (/dev/stdout redirected to one). Files in /dev/shm are files.
bool IsSystemLink(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::is_symlink(path, error)) return false;
  const std::string absolute = std::filesystem::absolute(path, error).lexically_normal().string();
  return !error && (absolute.rfind("/dev/", 0) == 0 || absolute.rfind("/proc/", 0) == 0);
}

// The path with symbolic links and "." / ".." resolved as far as it exists.
std::filesystem::path Resolved(const std::string& path) {
  std::error_code error;
  const std::filesystem::path absolute = std::filesystem::absolute(path, error);
  if (error) return std::filesystem::path(path).lexically_normal();
  const std::filesystem::path resolved = std::filesystem::weakly_canonical(absolute, error);
  return error ? absolute.lexically_normal() : resolved;
}

}  // namespace

OutputFile::OutputFile(const std::string& path) : path_(path) {
  struct stat status;
  const bool exists = stat(path.c_str(), &status) == 0;
  if (exists && S_ISDIR(status.st_mode)) {
    throw InputError(path, "is a directory: expected a file name for the output");
  }
  if ((exists && !S_ISREG(status.st_mode)) || IsSystemLink(path)) {
    // Appended where the link leads to a regular file: `>>` redirected
    // standard output keeps what it had (`>` has emptied it).
    const int append = exists && S_ISREG(status.st_mode) ? O_APPEND : 0;
    fd_ = open(path.c_str(), O_WRONLY | O_CLOEXEC | append);
    if (fd_ < 0) throw InputError(path, Why("cannot open the output", errno));
    return;
  }
#ifdef O_TMPFILE
  // An unnamed file in the output's directory: nothing to remove if the
  // process dies. Commit names it through /proc, so that has to be there.
  const std::filesystem::path parent = std::filesystem::path(path).parent_path();
  fd_ = open(parent.empty() ? "." : parent.c_str(), O_TMPFILE | O_WRONLY | O_CLOEXEC, 0644);
  if (fd_ >= 0 && access(ProcFdPath(fd_).c_str(), F_OK) == 0) {
    unnamed_ = true;
    fchmod(fd_, 0644);
    return;
  }
  if (fd_ >= 0) close(fd_);
#endif
  std::string pattern = path + ".tmp.XXXXXX";
  fd_ = mkstemp(pattern.data());
  if (fd_ < 0) throw InputError(path, Why("cannot create the output file", errno));
  temporary_ = std::move(pattern);
  fchmod(fd_, 0644);
}

OutputFile::~OutputFile() {
  if (fd_ >= 0) close(fd_);
  if (!temporary_.empty() && !committed_) unlink(temporary_.c_str());
}

void OutputFile::NameTheTemporary() {
  // A name like mkstemp's, six characters from the clock, the process and
  // a count; another on a clash (two processes writing one output).
  static constexpr char kLetters[] =
      "abcdefghijklmnopqrstuvwxyzABCDEFGHIJKLMNOPQRSTUVWXYZ0123456789";
  static std::atomic<uint64_t> count{0};
  for (int attempt = 0; attempt < 100; ++attempt) {
    const auto now = std::chrono::steady_clock::now().time_since_epoch().count();
    uint64_t bits = (static_cast<uint64_t>(now) * 6364136223846793005ULL) ^ (count++ << 40) ^
                    static_cast<uint64_t>(getpid());
    std::string name = path_ + ".tmp.";
    for (int k = 0; k < 6; ++k, bits /= 62) name += kLetters[bits % 62];
    if (linkat(AT_FDCWD, ProcFdPath(fd_).c_str(), AT_FDCWD, name.c_str(), AT_SYMLINK_FOLLOW) == 0) {
      temporary_ = std::move(name);
      return;
    }
    if (errno != EEXIST) break;
  }
  throw InputError(path_, Why("cannot name the output file", errno));
}

void OutputFile::Write(std::string_view data) {
  while (!data.empty()) {
    const ssize_t n = write(fd_, data.data(), data.size());
    if (n < 0) {
      if (errno == EINTR) continue;
      throw InputError(path_, Why("cannot write the output file", errno));
    }
    data.remove_prefix(static_cast<size_t>(n));
  }
}

void OutputFile::StartWriteback() {
#ifdef SYNC_FILE_RANGE_WRITE
  if (!in_place()) sync_file_range(fd_, 0, 0, SYNC_FILE_RANGE_WRITE);  // fsync decides
#endif
}

void OutputFile::Close() {
  if (fd_ < 0) return;
  // A device or pipe has nothing to make durable (fsync fails on a pipe).
  if (!synced_) {
    if (!in_place() && fsync(fd_) != 0) {
      throw InputError(path_, Why("cannot write the output file", errno));
    }
    synced_ = true;
  }
  if (unnamed_ && temporary_.empty()) return;  // Commit names it first
  const int closed = close(fd_);
  fd_ = -1;
  if (closed != 0) throw InputError(path_, Why("cannot write the output file", errno));
}

void OutputFile::Commit() {
  Close();
  if (unnamed_) {
    NameTheTemporary();
    Close();
  }
  if (!in_place() && std::rename(temporary_.c_str(), path_.c_str()) != 0) {
    throw InputError(path_, Why("cannot rename the output file into place", errno));
  }
  committed_ = true;
}

void WriteFileAtomically(const std::string& path, const std::string& content) {
  AtomicOutputSet set;
  set.Add(path, content);
  set.Commit();
}

AtomicOutputSet::~AtomicOutputSet() = default;  // each OutputFile removes its temporary

void AtomicOutputSet::Add(const std::string& path, const std::string& content) {
  auto file = std::make_unique<OutputFile>(path);
  if (file->in_place()) {  // a device or pipe: two outputs there replace nothing
    entries_.push_back({std::move(file), content});
    return;
  }
  // Two outputs of one set at one file: the later would silently replace
  // the earlier (--out and --report given the same name, say).
  for (const Entry& e : entries_) {
    const std::string& earlier = e.file->path();
    if (!e.file->in_place() && SameOutputPath(earlier, path)) {
      throw InputError(path, "named for two outputs" +
                                 (earlier == path ? std::string() : " (also as " + earlier + ")") +
                                 ": give each output its own file");
    }
  }
  file->Write(content);
  file->StartWriteback();
  entries_.push_back({std::move(file), std::string()});
}

void AtomicOutputSet::Commit() {
  // All temporaries were written (their writeback started) before any is
  // synced, so that the writes overlap; nothing is written in place and no
  // temporary renamed before all temporaries are durable. On a failure the
  // entries not yet committed remove their temporaries.
  try {
    for (Entry& e : entries_) {
      if (!e.file->in_place()) e.file->Close();
    }
    for (Entry& e : entries_) {
      if (e.file->in_place()) e.file->Write(e.content);
    }
    for (Entry& e : entries_) e.file->Commit();
  } catch (...) {
    entries_.clear();
    throw;
  }
  entries_.clear();
}

bool SameFile(const std::string& a, const std::string& b) {
  const std::optional<FileId> id = RegularFileId(a);
  return id && id == RegularFileId(b);
}

bool SameOutputPath(const std::string& a, const std::string& b) {
  return Resolved(a) == Resolved(b) || SameFile(a, b);
}

std::optional<std::pair<std::string, std::string>> FindOutputThatIsAnInput(
    const std::vector<std::string>& outputs, const std::vector<std::string>& inputs) {
  std::map<FileId, const std::string*> input_files;
  for (const std::string& input : inputs) {
    if (input.empty() || input == "-") continue;
    if (const std::optional<FileId> id = RegularFileId(input)) input_files.emplace(*id, &input);
  }
  for (const std::string& output : outputs) {
    if (output.empty() || output == "-") continue;
    const std::optional<FileId> id = RegularFileId(output);
    if (!id) continue;
    if (const auto found = input_files.find(*id); found != input_files.end()) {
      return std::pair(output, *found->second);
    }
  }
  return std::nullopt;
}

void RefuseToOverwriteInputs(const std::vector<std::string>& outputs,
                             const std::vector<std::string>& inputs) {
  if (const auto found = FindOutputThatIsAnInput(outputs, inputs)) {
    throw InputError(found->first, "refusing to overwrite the input file " + found->second);
  }
}

void CheckOutputsCanBeWritten(const std::vector<std::string>& outputs) {
  for (const std::string& path : outputs) {
    if (path.empty() || path == "-") continue;
    struct stat status;
    if (stat(path.c_str(), &status) == 0 && !S_ISREG(status.st_mode) && !S_ISDIR(status.st_mode)) {
      continue;  // a device or pipe: written in place when the content is there
    }
    const OutputFile probe(path);  // throws as the output would; removed unwritten
  }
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

void CheckDirectoryCanBeCreated(const std::string& dir) {
  namespace fs = std::filesystem;
  std::error_code error;
  if (dir.empty() || fs::exists(dir, error)) return;
  // The nearest part of the path that exists: "." for a relative path none
  // of which does.
  fs::path existing = fs::path(dir).lexically_normal();
  while (!existing.empty() && !fs::exists(existing, error) && existing != existing.parent_path()) {
    existing = existing.parent_path();
  }
  if (existing.empty()) existing = ".";
  if (!fs::is_directory(existing, error)) {
    throw InputError(dir,
                     "cannot create the output directory: " + std::string(std::strerror(ENOTDIR)));
  }
  std::string probe = (existing / ".armcal-probe-XXXXXX").string();
  if (mkdtemp(probe.data()) == nullptr) {
    throw InputError(dir,
                     "cannot create the output directory: " + std::string(std::strerror(errno)));
  }
  rmdir(probe.c_str());
}

}  // namespace armcal::io
