// Radius matcher of BIT descriptors (host/include/bitvo/matcher.hpp).
//
// Conventions: as in the header. The train positions are bucketed into a
// uniform grid of cells at least one radius wide (widened when the points
// spread so far that the grid would outgrow ~16 cells per point), so the
// candidates of a query lie in the 3x3 cells around its own (three ranges
// of the grid order, one per row); every candidate pair is visited once and
// updates both the query's and the train's best, which the mutual check needs.
#include "bitvo/matcher.hpp"

#include <algorithm>
#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace bitvo {

namespace {

bool usable(const Eigen::Vector2d& p) {
  return std::isfinite(p.x()) && std::isfinite(p.y()) && std::abs(p.x()) <= kMaxMatchCoordinate &&
         std::abs(p.y()) <= kMaxMatchCoordinate;
}

// Lexicographic (cost, squared pixel distance, index) order.
struct Best {
  int idx = -1;
  int d = 0;       // Hamming
  double cost = 0;
  double sq = 0;
  bool better(double cost_new, double sq_new, int idx_new) const {
    if (idx < 0) return true;
    if (cost_new != cost) return cost_new < cost;
    if (sq_new != sq) return sq_new < sq;
    return idx_new < idx;
  }
};

struct Grid {
  double x0 = 0, y0 = 0, cell = 1;
  int cols = 0, rows = 0;
  std::vector<int> start;  // cols * rows + 1 offsets into order
  std::vector<int> order;  // train indices by cell

  int col_of(double x) const { return std::clamp(static_cast<int>(std::floor((x - x0) / cell)), 0, cols - 1); }
  int row_of(double y) const { return std::clamp(static_cast<int>(std::floor((y - y0) / cell)), 0, rows - 1); }
};

Grid build_grid(const std::vector<Eigen::Vector2d>& px, const std::vector<char>& ok, double radius) {
  Grid g;
  double x1 = -std::numeric_limits<double>::infinity(), y1 = x1;
  g.x0 = std::numeric_limits<double>::infinity(), g.y0 = g.x0;
  int n = 0;
  for (size_t i = 0; i < px.size(); ++i) {
    if (!ok[i]) continue;
    ++n;
    g.x0 = std::min(g.x0, px[i].x()), g.y0 = std::min(g.y0, px[i].y());
    x1 = std::max(x1, px[i].x()), y1 = std::max(y1, px[i].y());
  }
  if (n == 0) return g;
  // A little wider than the radius so rounding in the cell index can never
  // put a candidate two cells away.
  g.cell = radius * 1.001;
  // 16 cells per point keeps radius-wide cells over a 256 x 256 image for
  // BIT-VO's 1,300 corners (at 4 the cells doubled and a query saw 4x the
  // candidates: BIT-VO's median frame was 11 % slower).
  const double cap = std::max(256.0, 16.0 * n);
  for (;;) {
    const double c = std::floor((x1 - g.x0) / g.cell) + 1, r = std::floor((y1 - g.y0) / g.cell) + 1;
    if (c * r <= cap) {
      g.cols = static_cast<int>(c), g.rows = static_cast<int>(r);
      break;
    }
    g.cell *= 2;
  }
  const size_t cells = static_cast<size_t>(g.cols) * static_cast<size_t>(g.rows);
  g.start.assign(cells + 1, 0);
  std::vector<int> cell_of(px.size(), -1);
  for (size_t i = 0; i < px.size(); ++i) {
    if (!ok[i]) continue;
    cell_of[i] = g.row_of(px[i].y()) * g.cols + g.col_of(px[i].x());
    ++g.start[static_cast<size_t>(cell_of[i]) + 1];
  }
  for (size_t c = 0; c < cells; ++c) g.start[c + 1] += g.start[c];
  g.order.resize(static_cast<size_t>(n));
  std::vector<int> fill(g.start.begin(), g.start.end() - 1);
  for (size_t i = 0; i < px.size(); ++i)
    if (cell_of[i] >= 0) g.order[static_cast<size_t>(fill[static_cast<size_t>(cell_of[i])]++)] = static_cast<int>(i);
  return g;
}

}  // namespace

void MatchOptions::validate() const {
  if (!(radius_px > 0.0 && radius_px <= 64.0))
    throw std::invalid_argument("MatchOptions::radius_px must be in (0, 64] px, got " + std::to_string(radius_px));
  if (max_hamming < 0 || max_hamming > 44)
    throw std::invalid_argument("MatchOptions::max_hamming must be in [0, 44], got " + std::to_string(max_hamming));
  if (!(pixel_weight >= 0.0 && pixel_weight <= 100.0))
    throw std::invalid_argument("MatchOptions::pixel_weight must be in [0, 100] bits/px, got " + std::to_string(pixel_weight));
  if (!(ratio > 0.0 && ratio <= 1.0))
    throw std::invalid_argument("MatchOptions::ratio must be in (0, 1], got " + std::to_string(ratio));
}

std::vector<Match> match_in_radius(const std::vector<Eigen::Vector2d>& query_px, const std::vector<uint64_t>& query_desc,
                                   const std::vector<Eigen::Vector2d>& train_px, const std::vector<uint64_t>& train_desc,
                                   const MatchOptions& o, MatchStats* stats) {
  o.validate();
  MatchStats st;
  std::vector<Match> out;
  if (query_px.size() != query_desc.size() || train_px.size() != train_desc.size()) {
    st.status = MatchStatus::size_mismatch;
    if (stats) *stats = st;
    return out;
  }
  const size_t nq = query_px.size(), nt = train_px.size();
  std::vector<char> q_ok(nq), t_ok(nt);
  for (size_t i = 0; i < nq; ++i) st.query_skipped += !(q_ok[i] = usable(query_px[i]));
  for (size_t i = 0; i < nt; ++i) st.train_skipped += !(t_ok[i] = usable(train_px[i]));

  const Grid g = build_grid(train_px, t_ok, o.radius_px);
  const double r2 = o.radius_px * o.radius_px;
  const double inf = std::numeric_limits<double>::infinity();
  std::vector<Best> q_best(nq), t_best(nt);
  std::vector<double> q_second(nq, inf);  // second least cost among the query's candidates
  if (g.cols > 0) {
    for (size_t q = 0; q < nq; ++q) {
      if (!q_ok[q]) continue;
      const Eigen::Vector2d& p = query_px[q];
      const double fc = std::floor((p.x() - g.x0) / g.cell), fr = std::floor((p.y() - g.y0) / g.cell);
      if (fc < -1 || fr < -1 || fc > g.cols || fr > g.rows) continue;  // no train within a cell
      const int c = static_cast<int>(fc), r = static_cast<int>(fr);
      bool in_radius = false;
      const int c_lo = std::max(0, c - 1), c_hi = std::min(g.cols - 1, c + 1);
      for (int rr = std::max(0, r - 1); rr <= std::min(g.rows - 1, r + 1); ++rr) {
        // The row's cells c_lo..c_hi are consecutive in the grid's order: one range.
        const size_t row = static_cast<size_t>(rr) * static_cast<size_t>(g.cols);
        const int k_end = g.start[row + static_cast<size_t>(c_hi) + 1];
        for (int k = g.start[row + static_cast<size_t>(c_lo)]; k < k_end; ++k) {
          const int t = g.order[static_cast<size_t>(k)];
          const double sq = (train_px[static_cast<size_t>(t)] - p).squaredNorm();
          if (sq > r2) continue;
          ++st.pairs_in_radius;
          in_radius = true;
          const int d = std::popcount(query_desc[q] ^ train_desc[static_cast<size_t>(t)]);
          if (d > o.max_hamming) continue;
          const double cost = d + o.pixel_weight * std::sqrt(sq);
          Best& b = q_best[q];
          if (b.idx >= 0) q_second[q] = std::min(q_second[q], std::max(cost, b.cost));
          if (b.better(cost, sq, t)) b = Best{t, d, cost, sq};
          Best& tb = t_best[static_cast<size_t>(t)];
          if (tb.better(cost, sq, static_cast<int>(q))) tb = Best{static_cast<int>(q), d, cost, sq};
        }
      }
      st.queries_in_radius += in_radius;
    }
  }

  // Tests in order; the conflict winner per train is the least query by the
  // same ordering.
  std::vector<Best> winner(nt);
  std::vector<char> pass(nq, 0);
  for (size_t q = 0; q < nq; ++q) {
    const Best& b = q_best[q];
    if (b.idx < 0) continue;
    ++st.queries_with_candidate;
    if (o.ratio_test && q_second[q] != inf && !(b.cost < o.ratio * q_second[q])) {
      ++st.rejected_ratio;
      continue;
    }
    if (o.mutual_best && t_best[static_cast<size_t>(b.idx)].idx != static_cast<int>(q)) {
      ++st.rejected_mutual;
      continue;
    }
    pass[q] = 1;
    Best& w = winner[static_cast<size_t>(b.idx)];
    if (w.better(b.cost, b.sq, static_cast<int>(q))) w = Best{static_cast<int>(q), b.d, b.cost, b.sq};
  }
  for (size_t q = 0; q < nq; ++q) {
    if (!pass[q]) continue;
    const Best& b = q_best[q];
    if (winner[static_cast<size_t>(b.idx)].idx != static_cast<int>(q)) {
      ++st.rejected_conflict;
      continue;
    }
    out.push_back(Match{static_cast<int>(q), b.idx, b.d, std::sqrt(b.sq)});
  }
  if (stats) *stats = st;
  return out;
}

}  // namespace bitvo
