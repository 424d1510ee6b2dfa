// AtomicOutputSet: files appear only at Commit, all together; a failed Add
// or a set destroyed without Commit leaves neither the files nor their
// temporaries; a commit replaces the previous files.
#include "armcal/io/atomic_file.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <filesystem>
#include <string>
#include <utility>
#include <vector>

#include "../testing/temp_files.h"
#include "armcal/io/input_error.h"

namespace armcal::io {
namespace {

std::vector<std::string> Entries(const std::string& dir) {
  std::vector<std::string> names;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    names.push_back(e.path().filename().string());
  }
  std::sort(names.begin(), names.end());
  return names;
}

TEST(AtomicOutputSet, FilesAppearOnlyAtCommitAndReplaceThePreviousOnes) {
  const testing::TempDir dir;
  dir.Write("b.json", "old");
  AtomicOutputSet set;
  set.Add(dir.File("a.yaml"), "alpha");
  set.Add(dir.File("b.json"), "beta");
  // Written to temporaries already, unnamed where the system can (a process
  // killed now leaves nothing); the final names are untouched.
  EXPECT_EQ(Entries(dir.path()).size(), testing::UnnamedTemporaries(dir.path()) ? 1u : 3u);
  EXPECT_FALSE(std::filesystem::exists(dir.File("a.yaml")));
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "old");
  set.Commit();
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"a.yaml", "b.json"}));
  EXPECT_EQ(testing::ReadFile(dir.File("a.yaml")), "alpha");
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "beta");
}

TEST(AtomicOutputSet, AFailedAddOrNoCommitLeavesNothing) {
  const testing::TempDir dir;
  dir.Write("b.json", "old");
  {
    AtomicOutputSet set;
    set.Add(dir.File("a.yaml"), "alpha");
    try {
      set.Add(dir.File("missing/b.json"), "beta");
      FAIL() << "no InputError";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("missing/b.json"), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("cannot create the output file"), std::string::npos);
    }
  }  // destroyed without Commit
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"b.json"}));
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "old");
  {
    AtomicOutputSet set;
    set.Add(dir.File("b.json"), "beta");
  }
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"b.json"}));
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "old");
}

// Two outputs named for one file (by the same name, another spelling of it,
// or a link to it): refused at the second Add, before anything is written.
TEST(AtomicOutputSet, TwoOutputsAtOneFileAreRefused) {
  const testing::TempDir dir;
  dir.Write("b.json", "old");
  std::filesystem::create_hard_link(dir.File("b.json"), dir.File("hard.json"));
  std::filesystem::create_symlink(dir.File("b.json"), dir.File("soft.json"));
  std::filesystem::create_directory(dir.File("sub"));
  const std::vector<std::pair<std::string, std::string>> pairs = {
      {dir.File("b.json"), dir.File("b.json")},
      {dir.File("b.json"), dir.path() + "/./b.json"},
      {dir.File("b.json"), dir.File("soft.json")},
      {dir.File("b.json"), dir.File("hard.json")},
      {dir.File("new.csv"), dir.File("sub/../new.csv")},
      {"relative.csv", "./relative.csv"}};
  for (const auto& [first, second] : pairs) {
    AtomicOutputSet set;
    set.Add(first, "beta");
    try {
      set.Add(second, "gamma");
      ADD_FAILURE() << "no InputError for " << first << " and " << second;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("named for two outputs"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "old");
  EXPECT_FALSE(std::filesystem::exists(dir.File("new.csv")));
  EXPECT_FALSE(std::filesystem::exists("relative.csv"));
  AtomicOutputSet set;  // different files are fine
  set.Add(dir.File("b.json"), "beta");
  set.Add(dir.File("c.json"), "gamma");
  set.Commit();
  EXPECT_EQ(testing::ReadFile(dir.File("b.json")), "beta");
}

TEST(AtomicOutputSet, ARenameThatFailsRemovesTheRemainingTemporaries) {
  const testing::TempDir dir;
  AtomicOutputSet set;
  set.Add(dir.File("a.yaml"), "alpha");
  set.Add(dir.File("c.html"), "gamma");
  // A directory appears under the second name after its Add: its rename fails.
  std::filesystem::create_directories(dir.File("c.html/inside"));
  EXPECT_THROW(set.Commit(), InputError);
  // The first was renamed before the failure; no temporary is left.
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"a.yaml", "c.html"}));
  EXPECT_TRUE(std::filesystem::is_directory(dir.File("c.html")));
}

TEST(AtomicOutputSet, ADirectoryIsRefusedAtAdd) {
  const testing::TempDir dir;
  std::filesystem::create_directory(dir.File("c.html"));
  AtomicOutputSet set;
  set.Add(dir.File("a.yaml"), "alpha");
  try {
    set.Add(dir.File("c.html"), "gamma");
    FAIL() << "no InputError";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("c.html: is a directory"), std::string::npos) << e.what();
  }
}

// A symbolic link under an output's name is replaced by the new file, not
// followed: an output named in /tmp must not write through a link that
// someone else put there.
TEST(AtomicOutputSet, ASymbolicLinkIsReplacedNotFollowed) {
  const testing::TempDir dir;
  dir.Write("target.csv", "theirs");
  std::filesystem::create_symlink(dir.File("target.csv"), dir.File("link.csv"));
  WriteFileAtomically(dir.File("link.csv"), "ours");
  EXPECT_FALSE(std::filesystem::is_symlink(dir.File("link.csv")));
  EXPECT_EQ(testing::ReadFile(dir.File("link.csv")), "ours");
  EXPECT_EQ(testing::ReadFile(dir.File("target.csv")), "theirs");
}

// A device (or pipe) cannot be replaced: renaming over /dev/null would put a
// regular file where the device was (as root, for every program on the
// machine). It is written in place, after the set's temporaries are durable
// and before any is renamed, so that a device that fails (/dev/full) leaves
// the set's files unwritten.
TEST(AtomicOutputSet, ADeviceIsWrittenInPlaceAndNeverReplaced) {
  struct stat status;
  if (stat("/dev/null", &status) != 0 || !S_ISCHR(status.st_mode) ||
      stat("/dev/full", &status) != 0 || !S_ISCHR(status.st_mode)) {
    GTEST_SKIP() << "no /dev/null and /dev/full character devices here";
  }
  const testing::TempDir dir;
  {
    AtomicOutputSet set;
    set.Add("/dev/null", "discarded");
    set.Add("/dev/null", "twice is fine: nothing is replaced");
    set.Add(dir.File("a.yaml"), "alpha");
    set.Commit();
  }
  EXPECT_EQ(testing::ReadFile(dir.File("a.yaml")), "alpha");
  {
    AtomicOutputSet set;
    set.Add(dir.File("a.yaml"), "beta");
    set.Add("/dev/full", "no room");
    try {
      set.Commit();
      ADD_FAILURE() << "no InputError";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("/dev/full: cannot write the output file"),
                std::string::npos)
          << e.what();
    }
  }
  EXPECT_EQ(testing::ReadFile(dir.File("a.yaml")), "alpha");
  EXPECT_EQ(Entries(dir.path()), (std::vector<std::string>{"a.yaml"}));
  for (const char* device : {"/dev/null", "/dev/full"}) {
    ASSERT_EQ(stat(device, &status), 0) << device;
    EXPECT_TRUE(S_ISCHR(status.st_mode)) << device << " was replaced";
  }
  EXPECT_FALSE(SameFile("/dev/null", "/dev/null"));  // not a regular file
}

// The check of a new output folder makes and removes one folder where the
// path first exists, and fails as CreateDirectories would.
TEST(CheckDirectoryCanBeCreated, ProbesTheNearestExistingFolderAndLeavesNothing) {
  const testing::TempDir dir;
  CheckDirectoryCanBeCreated(dir.File("new/deeper/out"));
  CheckDirectoryCanBeCreated(dir.File("new/"));
  CheckDirectoryCanBeCreated(dir.path());  // exists: nothing to do
  EXPECT_TRUE(Entries(dir.path()).empty());
  const std::string file = dir.Write("a_file", "mine");
  for (const std::string& under_a_file : {file + "/out", file + "/out/deeper"}) {
    try {
      CheckDirectoryCanBeCreated(under_a_file);
      FAIL() << "no InputError for " << under_a_file;
    } catch (const InputError& e) {
      EXPECT_EQ(std::string(e.what()),
                under_a_file + ": cannot create the output directory: Not a directory");
    }
    try {
      CreateDirectories(under_a_file);
      FAIL() << "CreateDirectories made " << under_a_file;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find("Not a directory"), std::string::npos) << e.what();
    }
  }
  EXPECT_EQ(Entries(dir.path()), std::vector<std::string>{"a_file"});
}

}  // namespace
}  // namespace armcal::io
