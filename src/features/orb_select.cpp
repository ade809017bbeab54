#include "features/orb_select.h"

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
  return {frame_coordinate(lx, p.width[0], p.width[level]), frame_coordinate(ly, p.height[0], p.height[level]), lx, ly,
          level, fast, response};
}

GridPlan plan_grid(const OrbOptions& o, int width, int height) {
  GridPlan g;
  g.limit = o.max_features;
  g.fast_threshold = o.fast_threshold;
  if (!o.grid) {
    g.cell_width = static_cast<float>(width);
    g.cell_height = static_cast<float>(height);
    return g;
  }
  g.cols = o.grid_cols;
  g.rows = o.grid_rows;
  g.quota = std::max(1, o.max_features / (g.cols * g.rows));
  g.cell_width = static_cast<float>(width) / g.cols;
  g.cell_height = static_cast<float>(height) / g.rows;
  return g;
}

bool stronger(const Candidate& a, const Candidate& b) {
  if (a.response != b.response) return a.response > b.response;
  if (a.level != b.level) return a.level < b.level;
  if (a.ly != b.ly) return a.ly < b.ly;
  return a.lx < b.lx;
}

void select_candidates(const OrbOptions& o, int width, int height, const std::vector<Candidate>& sorted,
                       std::vector<Candidate>& chosen) {
  const GridPlan g = plan_grid(o, width, height);
  const std::size_t limit = static_cast<std::size_t>(g.limit);
  const std::size_t n = sorted.size();
  std::vector<int> cell(n);
  std::vector<int> counts(static_cast<std::size_t>(g.cols * g.rows), 0);
  for (std::size_t i = 0; i < n; ++i) {
    cell[i] = grid_cell(g, sorted[i].x, sorted[i].y);
    if (sorted[i].fast > g.fast_threshold) ++counts[static_cast<std::size_t>(cell[i])];
  }
  // 0: left out; 1: admitted; 2: taken. Admitted and taken in input order,
  // so the taken ones come out in `stronger` order with no sort. With the
  // grid off (quota 0) only strong corners are admitted and the first pass
  // takes none.
  std::vector<unsigned char> state(n, 0);
  for (std::size_t i = 0; i < n; ++i)
    if (sorted[i].fast > g.fast_threshold || counts[static_cast<std::size_t>(cell[i])] * 4 < g.quota) state[i] = 1;
  std::fill(counts.begin(), counts.end(), 0);
  std::size_t taken = 0;
  for (std::size_t i = 0; i < n && taken < limit; ++i) {
    if (state[i] != 1) continue;
    int& k = counts[static_cast<std::size_t>(cell[i])];
    if (k < g.quota) {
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
  chosen.clear();
  chosen.reserve(taken);
  for (std::size_t i = 0; i < n; ++i)
    if (state[i] == 2) chosen.push_back(sorted[i]);
}

}  // namespace aeromosaic::orb
