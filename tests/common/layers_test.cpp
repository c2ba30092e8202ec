// The layering of docs/architecture.md §1, checked on every include of src/ and include/: a folder includes its own
// headers, the public headers of its layer or below, and the folders of lower layers only. So no algorithm module
// includes a controller (pipeline/) or the CLI, and no lower layer reaches up.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <regex>
#include <string>
#include <vector>

#include "test_paths.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;

// The layers, bottom up (docs/architecture.md §1). Folders of one rank do not include each other.
const std::map<std::string, int>& folder_rank() {
  static const std::map<std::string, int> r = {{"common", 0}, {"io", 1},       {"data", 2},
                                               {"pi3", 2},    {"features", 3}, {"eval", 4},
                                               {"align", 5},  {"pipeline", 6}, {"cli", 7}};
  return r;
}

// The public headers (include/airalign/) sit in the layer that implements them.
const std::map<std::string, int>& public_rank() {
  static const std::map<std::string, int> r = {
      {"error.h", 0},   {"types.h", 0},   {"version.h", 0}, {"config.h", 0},  {"feature_store.h", 3}, {"metric.h", 4},
      {"aligner.h", 6}, {"extract.h", 6}, {"train.h", 6},   {"predict.h", 6}, {"airalign.h", 6}};
  return r;
}

fs::path layers_root() {
  return fs::path(AIRALIGN_TEST_DATA).parent_path().parent_path();
}

struct IncludeLine {
  std::string file, target;
  int line;
};

// Every `#include "airalign/..."` or `<airalign/...>` of the C++ files under `dir`. An include of a relative path
// that climbs (`"../eval/report.h"`) or an airalign path with `..` in it (`"airalign/pipeline/../eval/x.h"`) would
// hide what it reaches: it is returned with the target "..", which no rule accepts.
std::vector<IncludeLine> includes_under(const fs::path& dir) {
  std::vector<IncludeLine> out;
  const std::regex inc(R"(^\s*#\s*include\s*[<"]airalign/([^">]+)[">])");
  const std::regex climbs(R"(^\s*#\s*include\s*[<"]([^">]*\.\.[^">]*)[">])");
  for (const auto& e : fs::recursive_directory_iterator(dir)) {
    const auto ext = e.path().extension();
    if (!e.is_regular_file() || (ext != ".h" && ext != ".hpp" && ext != ".cpp" && ext != ".cc" && ext != ".cxx" &&
                                 ext != ".inc" && ext != ".in"))
      continue;
    std::ifstream in(e.path());
    std::string line;
    for (int n = 1; std::getline(in, line); ++n) {
      std::smatch m;
      const auto file = fs::relative(e.path(), layers_root()).string();
      if (std::regex_search(line, m, climbs))
        out.push_back({file, "..", n});
      else if (std::regex_search(line, m, inc))
        out.push_back({file, m[1], n});
    }
  }
  return out;
}

// The rank of what "airalign/<target>" names, or -1 when it names nothing known.
int target_rank(const std::string& target, std::string* folder) {
  const auto slash = target.find('/');
  if (slash == std::string::npos) {
    *folder = "";
    auto it = public_rank().find(target);
    return it == public_rank().end() ? -1 : it->second;
  }
  *folder = target.substr(0, slash);
  auto it = folder_rank().find(*folder);
  return it == folder_rank().end() ? -1 : it->second;
}

TEST(Layers, NoIncludeReachesUpOrSideways) {
  const auto root = layers_root();
  std::vector<std::string> bad;
  size_t checked = 0;
  for (const auto& [name, rank] : folder_rank()) {
    for (const auto& i : includes_under(root / "src" / "airalign" / name)) {
      ++checked;
      std::string folder;
      const int r = target_rank(i.target, &folder);
      if (r < 0)
        bad.push_back(i.file + ":" + std::to_string(i.line) +
                      (i.target == ".." ? ": includes a path with \"..\" (it hides what it reaches)"
                                        : ": unknown airalign/" + i.target));
      else if (folder.empty() ? r > rank : folder != name && r >= rank)  // a public header: its layer or below
        bad.push_back(i.file + ":" + std::to_string(i.line) + ": " + name + " (layer " + std::to_string(rank) +
                      ") includes airalign/" + i.target + " (layer " + std::to_string(r) + ")");
    }
  }
  // The public headers include public headers only, never the private tree.
  for (const auto& i : includes_under(root / "include" / "airalign")) {
    ++checked;
    if (i.target.find('/') != std::string::npos || !public_rank().count(i.target))
      bad.push_back(i.file + ":" + std::to_string(i.line) + ": a public header includes airalign/" + i.target);
  }
  EXPECT_GT(checked, 300u);  // the scan saw the tree
  EXPECT_TRUE(bad.empty()) << [&] {
    std::string s;
    for (const auto& b : bad) s += b + "\n";
    return s;
  }();
}

// The CLI and the Python module bind options to the controllers (docs/architecture.md §1): besides their own
// files they include the controllers (pipeline/), the public headers, common/ (errors, progress, threads, devices)
// and io/json.h (the JSON type they print and parse), never an algorithm module's header.
TEST(Layers, TheCliAndThePythonModuleIncludeOnlyTheControllersAndCommon) {
  const auto root = layers_root();
  std::vector<std::string> bad;
  for (const auto& [dir, own] : std::vector<std::pair<fs::path, std::string>>{
           {root / "src" / "airalign" / "cli", "cli"}, {root / "python" / "src", ""}}) {
    ASSERT_TRUE(fs::is_directory(dir)) << dir;
    size_t checked = 0;
    for (const auto& i : includes_under(dir)) {
      ++checked;
      std::string folder;
      const bool ok =
          target_rank(i.target, &folder) >= 0 && (folder.empty() || folder == "pipeline" || folder == "common" ||
                                                  (!own.empty() && folder == own) || i.target == "io/json.h");
      if (!ok) bad.push_back(i.file + ":" + std::to_string(i.line) + ": includes airalign/" + i.target);
    }
    EXPECT_GT(checked, 5u) << dir << ": the scan saw its files";
  }
  EXPECT_TRUE(bad.empty()) << [&] {
    std::string s;
    for (const auto& b : bad) s += b + "\n";
    return s;
  }();
}

TEST(Layers, EveryFolderOfSrcHasARank) {
  for (const auto& e : fs::directory_iterator(layers_root() / "src" / "airalign"))
    if (e.is_directory()) {
      EXPECT_TRUE(folder_rank().count(e.path().filename().string())) << e.path();
    }
  for (const auto& e : fs::directory_iterator(layers_root() / "include" / "airalign"))
    EXPECT_TRUE(public_rank().count(e.path().filename().string()) || e.path().extension() == ".in") << e.path();
}

}  // namespace
}  // namespace airalign
