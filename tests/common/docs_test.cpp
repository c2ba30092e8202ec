// The repository explains itself: every `docs/<name>.md §N` a source file, test, script or document cites names a
// file of docs/ and a section heading in it ("## §N Title", "### §N.M Title"); so does every bare `§N`, read as a
// section of the document cited last before it (in a document of docs/: of one cited earlier on the same line, else
// of itself); every `docs/...` path names a file that exists, whatever it ends in; every source path such as
// `pi3/layers.h` or `cli/main_front.cpp` names a file of src/airalign/, tests/ or the root; and nothing cites a
// document that is not in the repository or a tracker's issue number, which a reader of the clone cannot follow.
#include <gtest/gtest.h>

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <functional>
#include <map>
#include <regex>
#include <set>
#include <sstream>
#include <string>
#include <vector>

#include <fmt/format.h>

#include "airalign/pipeline/ablation.h"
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
  for (const char* dir : {"src", "tests", "bench", "scripts", "docs", ".ci", "examples", "python"}) {
    if (!fs::exists(root / dir)) continue;
    for (const auto& e : fs::recursive_directory_iterator(root / dir)) {
      if (!e.is_regular_file()) continue;
      const auto ext = e.path().extension().string();
      const auto rel = fs::relative(e.path(), root).string();
      if (rel.rfind("tests/fuzz/", 0) == 0 && ext != ".cpp") continue;  // fuzz corpora: bytes, not prose
      if (ext == ".cpp" || ext == ".h" || ext == ".in" || ext == ".md" || ext == ".sh" || ext == ".txt" ||
          ext == ".py" || ext == ".pyi" || ext == ".cmake" || e.path().filename() == "run")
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

bool starts_a_path(const std::string& text, size_t at) {
  if (at == 0) return true;
  const char c = text[at - 1];
  return !(std::isalnum(static_cast<unsigned char>(c)) || c == ':' || c == '/' || c == '_' || c == '.' || c == '-');
}

// Every §N, wherever it stands: with its document (with its document, or in a list after it that may run over a line break) or bare, bound
// to the document cited last before it. Returns the problems found in one file's text.
std::vector<std::string> section_problems(const std::string& rel, const std::string& text,
                                          const std::set<std::string>& doc_names,
                                          const std::function<const std::set<std::string>&(const std::string&)>& sections,
                                          int* checked) {
  std::vector<std::string> out;
  const std::regex cite(R"((?:docs/)?([A-Za-z0-9_-]+\.md)((?:\s*(?:,|-|–|/|and)?\s*§[0-9]+(?:\.[0-9]+)?)*))");
  const std::regex num(R"(§([0-9]+(?:\.[0-9]+)?))");
  const bool in_docs = rel.rfind("docs/", 0) == 0 && rel.size() > 3 && rel.substr(rel.size() - 3) == ".md";
  const std::string self = in_docs ? fs::path(rel).filename().string() : "";
  struct Cite {
    size_t begin, end;
    std::string name;
  };
  std::vector<Cite> cites;
  for (auto it = std::sregex_iterator(text.begin(), text.end(), cite); it != std::sregex_iterator(); ++it) {
    const auto at = static_cast<size_t>(it->position(0));
    if (!starts_a_path(text, at)) continue;
    const std::string name = (*it)[1].str();
    const bool with_prefix = text.compare(at, 5, "docs/") == 0;
    if (!with_prefix && !doc_names.count(name)) continue;  // README.md, another project's file
    cites.push_back({at, at + static_cast<size_t>(it->length(0)), name});
  }
  auto line_no = [&](size_t p) { return 1 + std::count(text.begin(), text.begin() + static_cast<long>(p), '\n'); };
  for (auto it = std::sregex_iterator(text.begin(), text.end(), num); it != std::sregex_iterator(); ++it) {
    const auto p = static_cast<size_t>(it->position(0));
    const std::string n = (*it)[1].str();
    size_t line_start = p == 0 ? std::string::npos : text.rfind('\n', p - 1);
    line_start = line_start == std::string::npos ? 0 : line_start + 1;
    const std::string before = text.substr(line_start, p - line_start);
    const size_t hashes = before.find_first_not_of('#');
    if (hashes != std::string::npos && hashes > 0 && before.substr(hashes) == " ") continue;  // a heading
    const Cite* in_list = nullptr;
    const Cite* last = nullptr;
    for (const auto& c : cites) {
      if (c.begin <= p && p < c.end) in_list = &c;
      if (c.end <= p) last = &c;
    }
    std::string target;
    if (in_list)
      target = in_list->name;
    else if (in_docs)
      target = last && last->begin >= line_start ? last->name : self;
    else if (last)
      target = last->name;
    else {
      out.push_back(fmt::format("{}:{}: §{} with no document cited before it", rel, line_no(p), n));
      continue;
    }
    if (!doc_names.count(target)) continue;  // a missing document is reported by the citation test
    ++*checked;
    if (!sections(target).count(n))
      out.push_back(fmt::format("{}:{}: §{} is read as docs/{} §{}, a section it does not have", rel, line_no(p), n,
                                target, n));
  }
  return out;
}

TEST(Docs, EveryBareSectionNumberResolves) {
  const auto root = repo_root();
  std::set<std::string> names;
  for (const auto& e : fs::directory_iterator(root / "docs"))
    if (e.path().extension() == ".md") names.insert(e.path().filename().string());
  std::map<std::string, std::set<std::string>> cache;
  auto sections = [&](const std::string& name) -> const std::set<std::string>& {
    if (!cache.count(name)) cache[name] = sections_of(root / "docs" / name);
    return cache[name];
  };
  int checked = 0;
  for (const auto& f : text_files())
    for (const auto& p : section_problems(fs::relative(f, root).string(), slurp(f), names, sections, &checked))
      ADD_FAILURE() << p;
  EXPECT_GT(checked, 200);
  std::cout << checked << " section numbers checked, bare ones included\n";
  // the reader itself: a bare number binds to the document cited last; in docs/, to the document itself. (The
  // texts are put together from pieces, so that this file's own scan does not read them as citations.)
  const std::string d = std::string("docs") + "/", S = "\xC2\xA7";
  auto problems = [&](const std::string& rel, const std::string& text) {
    int n = 0;
    return section_problems(rel, text, names, sections, &n).size();
  };
  EXPECT_EQ(problems("src/x.h", "// " + d + "pi3.md " + S + "5 and then " + S + "9"), 0u);
  EXPECT_EQ(problems("src/x.h", "// see " + d + "pi3.md " + S + "5\n// later: " + S + "99"), 1u);
  EXPECT_EQ(problems("src/x.h", "// a section of nothing: " + S + "2"), 1u);
  EXPECT_EQ(problems(d + "pi3.md", d + "method.md " + S + "2.3; back here in " + S + "9"), 1u)
      << "a number on the line of another document's citation is that document's (method.md has no 9)";
  EXPECT_EQ(problems(d + "pi3.md", "see " + d + "method.md " + S + "2.3.\nHere " + S + "9 is ours."), 0u);
  EXPECT_EQ(problems(d + "pi3.md", "(" + d + "pairuav.md " + S + "6,\n" + S + "11)"), 0u);
  EXPECT_EQ(problems(d + "pi3.md", "## " + S + "42 a heading is not a citation"), 0u);
}

TEST(Docs, EveryDocsPathAndSourcePathNamesAFileThatExists) {
  const auto root = repo_root();
  const std::regex docs_path(R"(docs/([A-Za-z0-9_./-]*[A-Za-z0-9_-]))");
  const std::regex src_path(
      R"(((?:src/airalign/|src/|tests/|bench/|scripts/|examples/)?(?:cli|pi3|features|align|data|eval|io|common|pipeline|fuzz|matrix|sanitizers)/[A-Za-z0-9_]+\.(?:h|cpp|sh|in))\b)");
  int docs_refs = 0, src_refs = 0;
  for (const auto& f : text_files()) {
    const std::string text = slurp(f);
    const auto rel = fs::relative(f, root).string();
    for (auto it = std::sregex_iterator(text.begin(), text.end(), docs_path); it != std::sregex_iterator(); ++it) {
      if (!starts_a_path(text, static_cast<size_t>(it->position(0)))) continue;
      ++docs_refs;
      EXPECT_TRUE(fs::is_regular_file(root / "docs" / (*it)[1].str()))
          << rel << " names docs/" << (*it)[1].str() << ", which is not a file of the repository";
    }
    for (auto it = std::sregex_iterator(text.begin(), text.end(), src_path); it != std::sregex_iterator(); ++it) {
      if (!starts_a_path(text, static_cast<size_t>(it->position(0)))) continue;
      const std::string p = (*it)[1].str();
      ++src_refs;
      bool found = false;
      for (const auto& base : {root, root / "src" / "airalign", root / "src", root / "tests"})
        found = found || fs::exists(base / p);
      EXPECT_TRUE(found) << rel << " names " << p << ", which is neither in src/airalign/, tests/ nor the root";
    }
  }
  EXPECT_GT(docs_refs, 100);
  EXPECT_GT(src_refs, 100);
  std::cout << docs_refs << " docs/ paths and " << src_refs << " source paths checked\n";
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

// docs/method.md §7 keeps the paper's ablation values as data; `ablate` prints them from its own row table. Both
// must say the same: every row, its switch and its numbers, in the same order.
TEST(Docs, ThePapersAblationValuesInMethodMdAreThoseAblatePrints) {
  const auto text = slurp(repo_root() / "docs" / "method.md");
  const auto start = text.find("## §7");
  ASSERT_NE(start, std::string::npos);
  std::istringstream in(text.substr(start, text.find("\n## ", start + 1) - start));
  const std::regex row(R"(^\| [^|]+ \| (\w+) \| `?([^|`]+?)`? \| *([0-9.]*) *\| *([0-9.]*) *\| \**([0-9.]+)\** \|$)");
  size_t i = 0;
  const auto& rows = pipeline::ablation_rows();
  for (std::string line; std::getline(in, line);) {
    std::smatch m;
    if (!std::regex_match(line, m, row)) continue;
    ASSERT_LT(i, rows.size()) << line;
    const auto& r = rows[i++];
    EXPECT_EQ(m[1].str(), r.name) << line;
    EXPECT_EQ(m[2].str(), r.switch_text) << line;
    EXPECT_EQ(std::stod(m[5].str()), r.paper_score) << line;
    EXPECT_EQ(m[3].str().empty(), !r.paper_dist.has_value()) << line;
    EXPECT_EQ(m[4].str().empty(), !r.paper_ang.has_value()) << line;
    if (r.paper_dist) {
      EXPECT_EQ(std::stod(m[3].str()), *r.paper_dist) << line;
    }
    if (r.paper_ang) {
      EXPECT_EQ(std::stod(m[4].str()), *r.paper_ang) << line;
    }
  }
  EXPECT_EQ(i, rows.size()) << "docs/method.md §7 lists " << i << " of the " << rows.size() << " rows";
}

}  // namespace
}  // namespace airalign
