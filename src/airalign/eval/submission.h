// The CodaBench upload (docs/pairuav.md §7): a zip whose root holds exactly one entry, `result.txt`, no folder.
#pragma once

#include <cstddef>
#include <filesystem>
#include <optional>

namespace airalign::eval {

// Reads `result_txt_path`, checks it with the strict result.txt reader (and, when given, that it has
// `expected_rows` rows: 2,773,116 for the PairUAV test set, docs/pairuav.md §4), and writes `zip_path` atomically:
// built in a temp file beside it with libzip (deflate), fsynced, then renamed. The entry holds the file's bytes
// unchanged. Fails with a clear error (and no zip) on a malformed result.txt, or when built without libzip.
void write_submission_zip(const std::filesystem::path& zip_path, const std::filesystem::path& result_txt_path,
                          std::optional<size_t> expected_rows = std::nullopt);

// The entry name the challenge requires.
inline constexpr const char* kSubmissionEntry = "result.txt";

}  // namespace airalign::eval
