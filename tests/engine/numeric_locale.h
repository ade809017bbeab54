// A numeric locale whose decimal point is not '.', made by the test itself:
// localedef (libc-bin) compiles a locale of our own whose LC_NUMERIC is all
// it defines (the other categories are POSIX's) into a scratch folder, and
// LOCPATH points there, so no test depends on the locales a machine has
// generated. localedef reads its charmap from Debian's `locales` package
// (pipelines/install-deps.sh --tests installs it).
#pragma once

#include <clocale>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <locale>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>

#include <gtest/gtest.h>
#include <unistd.h>

namespace aeromosaic::testing {

// How the C library's printf and a C++ stream write 0.5 in the current
// C locale and C++ global locale: "0,5" under a comma-decimal locale.
inline std::string c_printf_half() {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%g", 0.5);
  return buf;
}
inline std::string stream_half() {
  std::ostringstream s;
  s << 0.5;
  return s.str();
}

// The locale in force really writes 0.5 as "0,5", in C and in C++: a test
// that ran under "C" for want of a locale would prove nothing.
inline ::testing::AssertionResult comma_decimal_point_in_force() {
  if (c_printf_half() != "0,5") return ::testing::AssertionFailure() << "printf(\"%g\", 0.5) gives " << c_printf_half();
  if (stream_half() != "0,5") return ::testing::AssertionFailure() << "a C++ stream writes 0.5 as " << stream_half();
  return ::testing::AssertionSuccess();
}

// While it lives, the process's C locale is a locale whose decimal point
// is `decimal_point` (a localedef symbol such as "<U002C>"), all of it, as
// `LC_ALL=de_DE.UTF-8 gst-launch-1.0` has it (it calls setlocale(LC_ALL,
// "")), and the C++ global locale writes numbers with the same point and
// grouping, as after std::locale::global(std::locale("")). Process-wide,
// since GStreamer's streaming threads see only that; restores both locales
// and LOCPATH, and removes the folder, when it goes.
class ScopedNumericLocale {
 public:
  // `charmap`: the decimal point's encoding ("UTF-8" for one beyond ASCII;
  // ANSI_X3.4-1968, plain ASCII, compiles in a fiftieth of the time).
  explicit ScopedNumericLocale(const std::string& decimal_point, const std::string& thousands_sep = "<U002E>",
                               const std::string& charmap = "ANSI_X3.4-1968") {
    static int made = 0;
    dir_ = std::filesystem::temp_directory_path() /
           ("aeromosaic-locale-" + std::to_string(::getpid()) + "-" + std::to_string(made++));
    std::filesystem::create_directories(dir_);
    const std::filesystem::path source = dir_ / "numeric.src";
    {
      std::FILE* f = std::fopen(source.c_str(), "w");
      if (!f) throw std::runtime_error("cannot write " + source.string());
      std::fprintf(f, "comment_char %%\nescape_char /\nLC_NUMERIC\ndecimal_point \"%s\"\nthousands_sep \"%s\"\n"
                   "grouping 3;3\nEND LC_NUMERIC\n", decimal_point.c_str(), thousands_sep.c_str());
      std::fclose(f);
    }
    // -c: write the locale although the categories left out draw warnings
    // (and exit status 1).
    const std::string log = (dir_ / "localedef.log").string();
    const std::string cmd = "localedef -c -i '" + source.string() + "' -f " + charmap + " '" +
                            (dir_ / kName).string() + "' > '" + log + "' 2>&1";
    const int rc = std::system(cmd.c_str());
    if (!std::filesystem::exists(dir_ / kName / "LC_NUMERIC")) {
      std::stringstream why;
      why << "localedef failed (status " << rc << "; its charmaps come with the locales package, which "
          << "pipelines/install-deps.sh --tests installs): " << std::ifstream(log).rdbuf();
      std::filesystem::remove_all(dir_);
      throw std::runtime_error(why.str());
    }
    if (const char* p = std::getenv("LOCPATH")) old_locpath_ = p;
    old_c_ = std::setlocale(LC_ALL, nullptr);
    old_cpp_ = std::locale();
    ::setenv("LOCPATH", dir_.c_str(), 1);
    if (!std::setlocale(LC_ALL, kName)) {
      restore();
      throw std::runtime_error(std::string("setlocale cannot load the locale localedef wrote in ") + dir_.string());
    }
    // A facet, not std::locale(kName): glibc 2.36's newlocale leaks its
    // LOCPATH search list, which LeakSanitizer reports. The point and the
    // separator are the C locale's first bytes, as libstdc++ takes them
    // for a named locale.
    const std::lconv* c = std::localeconv();
    std::locale::global(std::locale(std::locale::classic(), new Numpunct(c->decimal_point[0], c->thousands_sep[0])));
  }
  ~ScopedNumericLocale() { restore(); }
  ScopedNumericLocale(const ScopedNumericLocale&) = delete;
  ScopedNumericLocale& operator=(const ScopedNumericLocale&) = delete;

 private:
  void restore() {
    std::locale::global(old_cpp_);
    std::setlocale(LC_ALL, old_c_.c_str());
    if (old_locpath_) ::setenv("LOCPATH", old_locpath_->c_str(), 1);
    else ::unsetenv("LOCPATH");
    std::error_code ignored;
    std::filesystem::remove_all(dir_, ignored);
  }

  class Numpunct : public std::numpunct<char> {
   public:
    Numpunct(char point, char separator) : point_(point), separator_(separator) {}

   protected:
    char do_decimal_point() const override { return point_; }
    char do_thousands_sep() const override { return separator_; }
    std::string do_grouping() const override { return "\3"; }

   private:
    char point_, separator_;
  };

  static constexpr const char* kName = "aeromosaic_TEST";
  std::filesystem::path dir_;
  std::optional<std::string> old_locpath_;
  std::string old_c_;
  std::locale old_cpp_;
};

}  // namespace aeromosaic::testing
