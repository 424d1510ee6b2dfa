// Output that is never seen half-written: every file is written to a
// temporary name in its target directory, flushed, then renamed over the final
// name (rename is atomic on POSIX file systems). A group of files is renamed
// only after all of them were written, so a failed run leaves none.
//
//   armcal::io::AtomicOutputSet out;
//   out.Add(dir + "/report.json", json_text);   // written to a temporary now
//   out.Add(dir + "/calibrated_model.yaml", yaml_text);
//   out.Commit();                        // throws InputError on failure
//
// Add writes the temporary at once and starts its writeback, so that the
// disk works while the caller prepares the next file; Commit makes them all
// durable (fsync), then renames them. A set destroyed without Commit (an
// exception on the way) removes its temporaries.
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
  AtomicOutputSet() = default;
  AtomicOutputSet(const AtomicOutputSet&) = delete;
  AtomicOutputSet& operator=(const AtomicOutputSet&) = delete;
  ~AtomicOutputSet();

  /// Writes `content` to a temporary beside `path`; throws InputError naming
  /// `path` when it cannot, or when an earlier Add named the same file (the
  /// set's other temporaries stay until Commit or destruction).
  void Add(const std::string& path, const std::string& content);
  /// Syncs all temporaries, then renames them; on any failure removes the
  /// temporaries not yet renamed and throws InputError.
  void Commit();

 private:
  struct Temporary {
    std::string path;  // the final name
    std::string name;  // the temporary's
    int fd = -1;
  };
  static Temporary WriteTemporary(const std::string& path, const std::string& content);
  static void SyncTemporary(Temporary& temporary);
  void Discard();
  std::vector<Temporary> temporaries_;
};

/// True when both paths name the same existing file (same device and inode).
bool SameFile(const std::string& a, const std::string& b);

/// Creates `dir` and its missing parents; throws InputError when it cannot.
void CreateDirectories(const std::string& dir);

}  // namespace armcal::io
