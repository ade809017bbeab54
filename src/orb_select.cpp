#include "orb_select.h"

#include <algorithm>
#include <cmath>

namespace aeromosaic::orb {

Pyramid plan_pyramid(const OrbOptions& o, int width, int height) {
  Pyramid p;
  const int border = o.edge_threshold;
  p.border = std::max(border, 19);
  for (int l = 0; l < o.n_levels && l < kMaxLevels; ++l) {
    const float s = static_cast<float>(std::pow(double(o.scale_factor), double(l)));
    const int w = static_cast<int>(std::lround(width / s)), h = static_cast<int>(std::lround(height / s));
    if (w <= 2 * border + 1 || h <= 2 * border + 1) break;
    p.width[l] = w;
    p.height[l] = h;
    p.scale[l] = s;
    p.levels = l + 1;
  }
  // Shares fall geometrically with the level's area, as in ORB.
  const double f = 1.0 / o.scale_factor;
  double share = o.max_features * (1 - f) / (1 - std::pow(f, std::max(1, p.levels)));
  for (int l = 0; l < p.levels; ++l, share *= f)
    p.cap[l] = static_cast<int>(std::max(1.0, std::round(share * (o.grid ? 3 : 1))));
  return p;
}

int detection_threshold(const OrbOptions& o) {
  return std::min(o.fast_threshold, o.grid ? o.min_fast_threshold : o.fast_threshold);
}

Candidate make_candidate(const Pyramid& p, int level, int lx, int ly, int fast, float response) {
  // The level pixel's centre in frame pixels (as the resampling maps them).
  const float sx = float(p.width[0]) / p.width[level], sy = float(p.height[0]) / p.height[level];
  return {(lx + 0.5f) * sx - 0.5f, (ly + 0.5f) * sy - 0.5f, lx, ly, level, fast, response};
}

bool stronger(const Candidate& a, const Candidate& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.level != b.level) return a.level < b.level;
  if (a.ly != b.ly) return a.ly < b.ly;
  return a.lx < b.lx;
}

void select_candidates(const OrbOptions& o, int width, int height, const std::vector<Candidate>& sorted,
                       std::vector<Candidate>& chosen) {
  const std::size_t limit = static_cast<std::size_t>(o.max_features);
  chosen.clear();
  if (!o.grid) {
    for (const Candidate& c : sorted)
      if (c.fast > o.fast_threshold && chosen.size() < limit) chosen.push_back(c);
    return;
  }
  const int cols = o.grid_cols, rows = o.grid_rows, cells = cols * rows;
  const int quota = std::max(1, o.max_features / cells);
  const float cw = static_cast<float>(width) / cols, ch = static_cast<float>(height) / rows;
  const std::size_t n = sorted.size();
  std::vector<int> cell(n);
  std::vector<int> counts(static_cast<std::size_t>(cells), 0);
  for (std::size_t i = 0; i < n; ++i) {
    const Candidate& c = sorted[i];
    const int cx = std::min(cols - 1, std::max(0, static_cast<int>(c.x / cw)));
    const int cy = std::min(rows - 1, std::max(0, static_cast<int>(c.y / ch)));
    cell[i] = cy * cols + cx;
    if (c.fast > o.fast_threshold) ++counts[static_cast<std::size_t>(cell[i])];
  }
  // 0: left out; 1: admitted; 2: taken. Admitted and taken in input order,
  // so the taken ones come out in `stronger` order with no sort.
  std::vector<unsigned char> state(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (sorted[i].fast > o.fast_threshold || counts[static_cast<std::size_t>(cell[i])] * 4 < quota) state[i] = 1;
  std::fill(counts.begin(), counts.end(), 0);
  std::size_t taken = 0;
  for (std::size_t i = 0; i < n && taken < limit; ++i) {
    if (state[i] != 1) continue;
    int& k = counts[static_cast<std::size_t>(cell[i])];
    if (k < quota) {
      ++k;
      state[i] = 2;
      ++taken;
    }
  }
  for (std::size_t i = 0; i < n && taken < limit; ++i)
    if (state[i] == 1) {
      state[i] = 2;
      ++taken;
    }
  chosen.reserve(taken);
  for (std::size_t i = 0; i < n; ++i)
    if (state[i] == 2) chosen.push_back(sorted[i]);
}

}  // namespace aeromosaic::orb
