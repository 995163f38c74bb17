// Writing dataset files: every writer of calib/ goes through WriteFileAtomic, so that a file is
// whole or absent. (Reading a dataset folder's layout is the Python layer's: eurocalib.dataset.)
#pragma once

#include <string>

namespace eurocalib::io {

// Writes `text` to `path` atomically: a temp file in the same folder, fsync, rename. Creates
// missing parent folders. Throws FileError (errno, path) when the system refuses (full disk, ...).
// sync = false skips the fsync (~6 ms a file): for bulk files such as rendered frames, whose
// output folder only appears whole anyway.
void WriteFileAtomic(const std::string& path, const std::string& text, bool sync = true);

}  // namespace eurocalib::io
