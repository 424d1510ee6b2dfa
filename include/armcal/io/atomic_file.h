// Output that is never seen half-written: every file is written to a
// temporary beside the file it replaces, flushed, then renamed over it
// (rename is atomic on POSIX file systems). A group of files is renamed only
// after all of them were written, so a failed run leaves none.
//
// On Linux the temporary has no name until Commit (O_TMPFILE, linked by
// its /proc/self/fd name just before the rename), so that a run interrupted
// (Ctrl-C), terminated or killed (SIGKILL, the OOM killer) leaves nothing in
// the output's directory either; where the file system or the system has
// no O_TMPFILE or /proc, it is a named temporary, `<name>.tmp.XXXXXX`,
// removed on every failure the process survives.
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
// What is replaced is the name: a symbolic link there is replaced by the new
// file, never followed (an output named in /tmp does not write through a link
// someone else put there). A name that leads to something that is not a
// regular file (/dev/null, a named pipe), and a link in /dev or /proc
// (/dev/stdout), is written in place, since renaming over it would put a
// regular file where the device was; such an output is written at Commit,
// after every temporary of its set is durable.
//
// Thread safety: an AtomicOutputSet or OutputFile is one writer's; the free
// functions are reentrant (concurrent writes to the same path race at the
// file system).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace armcal::io {

/// Writes `content` to `path` through a temporary file and a rename.
/// Throws InputError naming the path when the file cannot be written.
void WriteFileAtomically(const std::string& path, const std::string& content);

/// One output file, written as the header says: through a temporary that
/// Commit renames over `path`, or in place for a device or pipe. Destroyed
/// without Commit, it removes its temporary.
class OutputFile {
 public:
  /// Opens the temporary (or the device or pipe); throws InputError naming
  /// `path` when it cannot, or when `path` is a directory.
  explicit OutputFile(const std::string& path);
  OutputFile(const OutputFile&) = delete;
  OutputFile& operator=(const OutputFile&) = delete;
  ~OutputFile();

  /// Throws InputError naming the path when the bytes cannot be written.
  void Write(std::string_view data);
  /// Starts the temporary's writeback without waiting for it (a hint).
  void StartWriteback();
  /// Makes a temporary durable (fsync) and closes it (an unnamed one stays
  /// open for Commit to name it); closes an output written in place. Throws
  /// InputError on failure.
  void Close();
  /// Close, then the rename into place. Throws InputError on failure.
  void Commit();

  const std::string& path() const { return path_; }  // as the caller named it
  bool in_place() const { return !unnamed_ && temporary_.empty(); }

 private:
  // Links the unnamed temporary to a fresh name beside path_ (temporary_).
  void NameTheTemporary();

  std::string path_;       // as the caller named it, for messages
  std::string temporary_;  // the named temporary; empty in place or while unnamed
  bool unnamed_ = false;   // an O_TMPFILE temporary, named at Commit
  bool synced_ = false;    // Close has made the temporary durable
  int fd_ = -1;
  bool committed_ = false;
};

class AtomicOutputSet {
 public:
  AtomicOutputSet() = default;
  AtomicOutputSet(const AtomicOutputSet&) = delete;
  AtomicOutputSet& operator=(const AtomicOutputSet&) = delete;
  ~AtomicOutputSet();

  /// Writes `content` to a temporary beside `path` (or, for a device or
  /// pipe, keeps it for Commit); throws InputError naming
  /// `path` when it cannot, or when an earlier Add named the same file (the
  /// set's other temporaries stay until Commit or destruction).
  void Add(const std::string& path, const std::string& content);
  /// Syncs all temporaries, writes the outputs written in place, then renames
  /// the temporaries; on any failure removes the temporaries not yet renamed
  /// and throws InputError.
  void Commit();

 private:
  struct Entry {
    std::unique_ptr<OutputFile> file;
    std::string content;  // kept only for an output written in place
  };
  std::vector<Entry> entries_;
};

/// True when both paths name the same existing regular file (same device and
/// inode). A terminal or pipe read and written at once is not one file.
bool SameFile(const std::string& a, const std::string& b);

/// True when the two names lead to one file, whether or not it exists yet:
/// the same path once resolved (links, "..", "./"), or SameFile.
bool SameOutputPath(const std::string& a, const std::string& b);

/// The first of `outputs` that is the same existing regular file as one of
/// `inputs` (as SameFile; empty names and "-" are skipped), with that input;
/// nullopt when none is. Each path is looked up once, so that a batch of
/// many arms checks in linear time.
std::optional<std::pair<std::string, std::string>> FindOutputThatIsAnInput(
    const std::vector<std::string>& outputs, const std::vector<std::string>& inputs);

/// Throws InputError naming the output when FindOutputThatIsAnInput finds
/// one: a program never writes over what it reads.
void RefuseToOverwriteInputs(const std::vector<std::string>& outputs,
                             const std::vector<std::string>& inputs);

/// Throws the InputError that writing one of `outputs` would, before the
/// work that makes their content: a missing folder, a directory, no
/// permission (empty names and "-" are skipped). Leaves nothing behind; a
/// device or pipe is not opened (a reader of a pipe would see its end).
void CheckOutputsCanBeWritten(const std::vector<std::string>& outputs);

/// Creates `dir` and its missing parents; throws InputError when it cannot.
void CreateDirectories(const std::string& dir);

/// Throws the InputError that CreateDirectories(dir) would, before the work,
/// for a `dir` that does not exist yet: creates and removes a directory in
/// the nearest part of its path that exists, so nothing is left behind.
/// Does nothing for a `dir` that exists.
void CheckDirectoryCanBeCreated(const std::string& dir);

}  // namespace armcal::io
