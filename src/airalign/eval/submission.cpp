#include "airalign/eval/submission.h"

#include <string>

#include "airalign/common/error.h"
#include "airalign/common/fs.h"
#include "airalign/config.h"
#include "airalign/eval/result_txt.h"

#if AIRALIGN_HAVE_LIBZIP
#include <zip.h>
#endif

namespace airalign::eval {

void write_submission_zip(const std::filesystem::path& zip_path, const std::filesystem::path& result_txt_path,
                          std::optional<size_t> expected_rows) {
  // Zip exactly the bytes that were checked (a re-read could see another file).
  std::string bytes = read_file(result_txt_path);
  ResultRows rows = parse_result_txt(bytes, result_txt_path.string());
  if (expected_rows && rows.size() != *expected_rows)
    fail("{}: {} rows, the submission needs {}", result_txt_path.string(), rows.size(), *expected_rows);
  if (rows.size() == 0) fail("{}: no rows: refusing to package an empty submission", result_txt_path.string());
#if AIRALIGN_HAVE_LIBZIP
  const std::filesystem::path tmp = temp_path_for(zip_path);
  struct Cleanup {
    const std::filesystem::path& p;
    bool keep = false;
    ~Cleanup() {
      if (!keep) {
        std::error_code ec;
        std::filesystem::remove(p, ec);
      }
    }
  } cleanup{tmp};

  int code = 0;
  zip_t* za = zip_open(tmp.c_str(), ZIP_CREATE | ZIP_EXCL, &code);
  if (!za) {
    zip_error_t err;
    zip_error_init_with_code(&err, code);
    std::string msg = zip_error_strerror(&err);
    zip_error_fini(&err);
    fail("{}: cannot create zip {}: {}", zip_path.string(), tmp.string(), msg);
  }
  auto zip_fail = [&](const char* what) {
    std::string msg = zip_strerror(za);
    zip_discard(za);
    fail("{}: {}: {}", zip_path.string(), what, msg);
  };
  zip_source_t* src = zip_source_buffer(za, bytes.data(), bytes.size(), 0);
  if (!src) zip_fail("cannot create the entry's source");
  zip_int64_t idx = zip_file_add(za, kSubmissionEntry, src, ZIP_FL_ENC_UTF_8);
  if (idx < 0) {
    zip_source_free(src);
    zip_fail("cannot add result.txt");
  }
  if (zip_set_file_compression(za, static_cast<zip_uint64_t>(idx), ZIP_CM_DEFLATE, 9) != 0)
    zip_fail("cannot set compression");
  if (zip_close(za) != 0) zip_fail("cannot write the zip");
  fsync_path(tmp, false);
  std::error_code ec;
  std::filesystem::rename(tmp, zip_path, ec);
  if (ec) fail("{}: cannot move temp file into place: {}", zip_path.string(), ec.message());
  cleanup.keep = true;
  fsync_path(zip_path.parent_path(), true);
#else
  fail("{}: this airalign was built without libzip (install libzip-dev and rebuild) and cannot write zips",
       zip_path.string());
#endif
}

}  // namespace airalign::eval
