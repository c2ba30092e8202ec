// Line splitting shared by the strict text readers (result.txt, predictions.csv): '\n' ends a line, "\r\n" is
// accepted as a line end, the final newline is optional, and line numbers are 1-based.
#pragma once

#include <functional>
#include <string>
#include <string_view>

namespace airalign::eval {

// Fails "<name>:<line>:<column>: NUL byte ..." if `text` holds a NUL anywhere; then calls fn(line, line_no) for
// every line, without its "\n" or "\r\n". A text that ends with '\n' has no extra empty line after it; an empty
// text has no lines.
void for_each_line(std::string_view text, const std::string& name,
                   const std::function<void(std::string_view line, size_t line_no)>& fn);

// Fails on a control byte other than tab (e.g. a '\r' that did not end the line) or a non-ASCII byte (a UTF-8
// byte-order mark gets its own message), naming the file, line and 1-based column.
void check_line_bytes(std::string_view line, const std::string& name, size_t line_no);

}  // namespace airalign::eval
