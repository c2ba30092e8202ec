// The repository explains itself: every `docs/<name>.md §N` a source file, test, script or document cites names a
// file of docs/ and a section heading in it ("## §N Title", "### §N.M Title"); nothing cites a document that is not
// in the repository or a tracker's issue number, which a reader of the clone cannot follow.
#include <gtest/gtest.h>

#include <cctype>
#include <filesystem>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include "test_util.h"

namespace airalign {
namespace {

namespace fs = std::filesystem;
using test::slurp;

// The repository root: tests/data is tests/data of the checkout.
fs::path repo_root() {
  return fs::path(test::data_path("")).parent_path().parent_path().parent_path();
}

// Text files of the repository that can cite documents: sources, tests, benchmarks, scripts, docs, the README.
std::vector<fs::path> text_files() {
  std::vector<fs::path> out;
  const auto root = repo_root();
  for (const char* dir : {"src", "tests", "bench", "scripts", "docs", ".ci"}) {
    if (!fs::exists(root / dir)) continue;
    for (const auto& e : fs::recursive_directory_iterator(root / dir)) {
      if (!e.is_regular_file()) continue;
      const auto ext = e.path().extension().string();
      const auto rel = fs::relative(e.path(), root).string();
      if (rel.rfind("tests/fuzz/", 0) == 0 && ext != ".cpp") continue;  // fuzz corpora: bytes, not prose
      if (ext == ".cpp" || ext == ".h" || ext == ".in" || ext == ".md" || ext == ".sh" || ext == ".txt" ||
          e.path().filename() == "run")
        out.push_back(e.path());
    }
  }
  for (const char* f : {"README.md", "CMakeLists.txt"}) out.push_back(root / f);
  return out;
}

// The section numbers of a document: headings "#... §N" or "#... §N.M".
std::set<std::string> sections_of(const fs::path& doc) {
  std::set<std::string> s;
  std::istringstream in(slurp(doc));
  const std::regex head(R"(^#+ §([0-9]+(?:\.[0-9]+)?)\b)");
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (std::regex_search(line, m, head)) s.insert(m[1].str());
  }
  return s;
}

TEST(Docs, EveryCitedDocumentAndSectionExists) {
  const auto root = repo_root();
  std::map<std::string, std::set<std::string>> docs;
  // "docs/<name>.md" then, optionally, "§N", "§N.M", and more of them joined by ", ", "-", "–", "/" or " and ".
  const std::regex cite(R"(docs/([A-Za-z0-9_-]+\.md)((?:\s*(?:,|-|–|/|and)?\s*§[0-9]+(?:\.[0-9]+)?)*))");
  const std::regex num(R"(§([0-9]+(?:\.[0-9]+)?))");
  int citations = 0, sections = 0;
  for (const auto& f : text_files()) {
    const std::string text = slurp(f);
    const auto rel = fs::relative(f, root).string();
    for (auto it = std::sregex_iterator(text.begin(), text.end(), cite); it != std::sregex_iterator(); ++it) {
      // "REPO:docs/X.md" or "other/docs/X.md" is another repository's file (docs/pairuav.md cites sources so)
      const auto at = static_cast<size_t>(it->position(0));
      if (at > 0 && (std::isalnum(static_cast<unsigned char>(text[at - 1])) || text[at - 1] == ':' ||
                     text[at - 1] == '/' || text[at - 1] == '_' || text[at - 1] == '.'))
        continue;
      const std::string name = (*it)[1].str();
      const fs::path doc = root / "docs" / name;
      ++citations;
      if (!fs::exists(doc)) {
        ADD_FAILURE() << rel << " cites docs/" << name << ", which does not exist";
        continue;
      }
      if (!docs.count(name)) docs[name] = sections_of(doc);
      const std::string nums = (*it)[2].str();
      for (auto n = std::sregex_iterator(nums.begin(), nums.end(), num); n != std::sregex_iterator(); ++n) {
        ++sections;
        EXPECT_TRUE(docs[name].count((*n)[1].str()))
            << rel << " cites docs/" << name << " §" << (*n)[1].str() << ", a section it does not have";
      }
    }
  }
  // The tree does cite its documents (so this test reads what it should).
  EXPECT_GT(citations, 50);
  EXPECT_GT(sections, 50);
  std::cout << citations << " citations of docs/, " << sections << " section numbers checked\n";
}

TEST(Docs, NothingCitesADocumentOutsideTheRepositoryOrAnIssueNumber) {
  const auto root = repo_root();
  // Spelt in pieces so that this file does not match itself.
  const std::vector<std::string> outside = {
      std::string("airalign-") + "method.md", std::string("pi3-") + "architecture.md",
      std::string("conventions") + ".md",     std::string("cpu-") + "stack.md",
      std::string("shared/") + "docs",        std::string("../") + "shared"};
  const std::regex issue(std::string(R"(\b[Ii]ssue)") + R"( #?[0-9]+)");
  for (const auto& f : text_files()) {
    const std::string text = slurp(f);
    const auto rel = fs::relative(f, root).string();
    for (const auto& o : outside) EXPECT_EQ(text.find(o), std::string::npos) << rel << " cites " << o;
    std::smatch m;
    EXPECT_FALSE(std::regex_search(text, m, issue)) << rel << " cites \"" << m.str() << "\"";
  }
  // and docs/ holds the three documents the code cites most
  for (const char* d : {"method.md", "pi3.md", "pairuav.md"}) EXPECT_TRUE(fs::exists(root / "docs" / d)) << d;
}

}  // namespace
}  // namespace airalign
