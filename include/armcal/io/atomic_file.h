// Output that is never seen half-written: every file is written to a
// temporary name in its target directory, flushed, then renamed over the final
// name (rename is atomic on POSIX file systems). A group of files is renamed
// only after all of them were written, so a failed run leaves none.
//
//   armcal::io::AtomicOutputSet out;
//   out.Add(dir + "/report.json", json_text);
//   out.Add(dir + "/calibrated_model.yaml", yaml_text);
//   out.Commit();                        // throws InputError on failure
//
// Thread safety: an AtomicOutputSet is one writer's; the free functions are
// reentrant (concurrent writes to the same path race at the file system).
#pragma once

#include <string>
#include <utility>
#include <vector>

namespace armcal::io {

/// Writes `content` to `path` through a temporary file and a rename.
/// Throws InputError naming the path when the file cannot be written.
void WriteFileAtomically(const std::string& path, const std::string& content);

class AtomicOutputSet {
 public:
  void Add(std::string path, std::string content);
  /// Writes all temporaries, then renames them; on any failure removes the
  /// temporaries written so far and throws InputError.
  void Commit();

 private:
  std::vector<std::pair<std::string, std::string>> files_;
};

/// True when both paths name the same existing file (same device and inode).
bool SameFile(const std::string& a, const std::string& b);

/// Creates `dir` and its missing parents; throws InputError when it cannot.
void CreateDirectories(const std::string& dir);

}  // namespace armcal::io
