// The CUDA matchers behind the Matcher interface: the device finds the two
// nearest candidates per query, the CPU applies the same acceptance rules
// (select_matches), so results are identical to the CPU matchers'.
#include <stdexcept>

#include "aeromosaic_cuda.h"
#include "matching/matcher.h"
#include "matching/nearest.h"

namespace aeromosaic {

namespace {

void to_nearest(const std::vector<cuda::Nearest>& in, std::vector<Nearest2>& out) {
  out.resize(in.size());
  for (std::size_t i = 0; i < in.size(); ++i) {
    out[i].index1 = in[i].index1;
    out[i].distance1 = in[i].distance1;
    out[i].index2 = in[i].index2;
    out[i].distance2 = in[i].distance2;
  }
}

class CudaMatcher final : public Matcher {
 public:
  CudaMatcher(MatcherKind kind, const MatcherOptions& o) : kind_(kind), options_(o) {}
  MatcherKind kind() const override { return kind_; }
  Backend backend() const override { return Backend::Cuda; }
  std::size_t train_size() const override { return train_.size() / kDescriptorWords; }

  // A view with a device copy is read there (no upload); the host words are
  // still kept for the mutual check's reverse search.
  void train(DescriptorView train) override {
    train_.assign(train.words, train.words + train.count * kDescriptorWords);
    if (train.device) device_.train(train.device, train.count, tables(), true);
    else device_.train(train_.data(), train.count, tables());
  }

  void match(DescriptorView query, std::vector<Match>& out) override {
    search(device_, query, raw_);
    to_nearest(raw_, forward_);
    if (options_.mutual) {
      if (query.device) reverse_device_.train(query.device, query.count, tables(), true);
      else reverse_device_.train(query.words, query.count, tables());
      search(reverse_device_, {train_.data(), train_size()}, raw_);
      to_nearest(raw_, reverse_);
      select_matches(forward_, &reverse_, options_, out);
    } else {
      select_matches(forward_, nullptr, options_, out);
    }
  }

 private:
  int tables() const { return kind_ == MatcherKind::HashTables ? options_.n_tables : 0; }
  void search(cuda::DeviceMatcher& d, DescriptorView q, std::vector<cuda::Nearest>& out) {
    const bool on_device = q.device != nullptr;
    const std::uint64_t* words = on_device ? q.device : q.words;
    if (kind_ == MatcherKind::HashTables) d.search_hash(words, q.count, out, on_device);
    else d.search_brute_force(words, q.count, out, on_device);
  }

  MatcherKind kind_;
  MatcherOptions options_;
  std::vector<std::uint64_t> train_;
  cuda::DeviceMatcher device_, reverse_device_;
  std::vector<cuda::Nearest> raw_;
  std::vector<Nearest2> forward_, reverse_;
};

}  // namespace

std::unique_ptr<Matcher> make_cuda_matcher(MatcherKind kind, const MatcherOptions& options) {
  if (!cuda_available()) throw std::runtime_error("CUDA matcher unavailable: " + cuda_unavailable_reason());
  return std::make_unique<CudaMatcher>(kind, options);
}

}  // namespace aeromosaic
