// A* (paper 2, eqs. 2-7) and the widest-path (bottleneck) search on a 3-D voxel grid with anisotropic spacing.
//
// Volumes are C-contiguous arrays indexed [z][y][x] (slowest to fastest); spacing is given in the same
// order. Search state lives in lazily allocated 8x8x8 blocks, so the memory the search needs grows with the
// region it touches, not with the volume (a query through a nasal passage of a 512x512x343 CT touches a
// small fraction of it), while the cost g stays in double precision.
#pragma once

#include <algorithm>
#include <array>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include <Eigen/Core>

namespace raess {

using Vec3 = Eigen::Vector3d;
using Idx3 = std::array<std::int64_t, 3>;  // (z, y, x)

struct Grid {
  std::int64_t nz, ny, nx;
  Vec3 spacing;  // (sz, sy, sx) in mm
  std::int64_t size() const { return nz * ny * nx; }
  bool inside(std::int64_t z, std::int64_t y, std::int64_t x) const {
    return z >= 0 && y >= 0 && x >= 0 && z < nz && y < ny && x < nx;
  }
  std::int64_t flat(std::int64_t z, std::int64_t y, std::int64_t x) const { return (z * ny + y) * nx + x; }
  Idx3 unflat(std::int64_t i) const { return {i / (ny * nx), (i / nx) % ny, i % nx}; }
};

// The 26 neighbour offsets and their step lengths in mm (eq. 6 applied to one step).
struct Neighbourhood {
  std::array<std::array<int, 3>, 26> d{};
  std::array<double, 26> length{};
  explicit Neighbourhood(const Vec3& s) {
    int n = 0;
    for (int dz = -1; dz <= 1; ++dz)
      for (int dy = -1; dy <= 1; ++dy)
        for (int dx = -1; dx <= 1; ++dx) {
          if (!dz && !dy && !dx) continue;
          d[n] = {dz, dy, dx};
          length[n] = Vec3(dz * s[0], dy * s[1], dx * s[2]).norm();
          ++n;
        }
  }
};

// Per-voxel search state in lazily allocated blocks of 8x8x8 voxels.
template <typename Value>
class BlockStore {
 public:
  static constexpr int B = 8;
  static constexpr int B3 = B * B * B;
  struct Block {
    Value value[B3];
    std::uint8_t state[B3];  // bit 7: closed; bits 0-4: parent direction + 1 (0 = none)
  };
  BlockStore(const Grid& g, Value init)
      : bz_((g.nz + B - 1) / B), by_((g.ny + B - 1) / B), bx_((g.nx + B - 1) / B), init_(init),
        blocks_(static_cast<std::size_t>(bz_ * by_ * bx_)) {}
  // returns (block, offset) for a voxel, allocating its block on first use
  Block& at(std::int64_t z, std::int64_t y, std::int64_t x, int& off) {
    auto& p = blocks_[static_cast<std::size_t>(((z / B) * by_ + y / B) * bx_ + x / B)];
    if (!p) {
      p.reset(new Block);
      for (int i = 0; i < B3; ++i) {
        p->value[i] = init_;
        p->state[i] = 0;
      }
      ++allocated_;
    }
    off = static_cast<int>(((z % B) * B + y % B) * B + x % B);
    return *p;
  }
  std::size_t bytes() const {
    return allocated_ * sizeof(Block) + blocks_.size() * sizeof(std::unique_ptr<Block>);
  }

 private:
  std::int64_t bz_, by_, bx_;
  Value init_;
  std::vector<std::unique_ptr<Block>> blocks_;
  std::size_t allocated_ = 0;
};

struct SearchParams {
  double radius = 0.0;         // endoscope tip radius R = D/2 (mm)
  bool edge_check = false;     // the whole straight step, not only its end voxels, keeps R from tissue
  double cost_weight = 0.0;    // optional clearance cost w >= 0 (0: pure path length)
  double cost_margin = 2.0;    // the cost applies where clearance - R < margin (mm)
};

struct SearchResult {
  bool found = false;
  double cost = 0.0;            // g(target): the path length when cost_weight == 0
  std::vector<std::int64_t> path;  // flat indices, start to target
  std::int64_t expanded = 0;    // nodes moved to the closed list
  std::int64_t pushed = 0;      // open-list insertions
  std::size_t peak_bytes = 0;   // the search's own memory: block store + open list at its largest
};

// Passability of voxels and steps: either a binary mask (nonzero = free) or a clearance field (mm,
// 0 in tissue) with the scope radius; the clearance version also gives the optional step cost.
struct MaskTerrain {
  const std::uint8_t* free;
  bool node_ok(std::int64_t i) const { return free[i] != 0; }
  bool step_ok(std::int64_t, std::int64_t, double) const { return true; }
  double step_cost(std::int64_t, std::int64_t, double len) const { return len; }
  // widest-path value of a voxel / a step: 1 if free (a mask has no clearance)
  double node_width(std::int64_t i) const { return free[i] ? 1.0 : 0.0; }
  double step_width(std::int64_t a, std::int64_t b, double) const { return (free[a] && free[b]) ? 1.0 : 0.0; }
};

struct ClearanceTerrain {
  const float* c;
  SearchParams p;
  double r2;
  ClearanceTerrain(const float* c_, const SearchParams& p_) : c(c_), p(p_), r2(p_.radius * p_.radius) {}
  bool node_ok(std::int64_t i) const { return c[i] > 0.0f && c[i] >= p.radius; }
  // Edge check: a tissue voxel centre T is at least sqrt(min(c_a, c_b)^2 - L^2/4) from every point of the
  // segment a-b (from |TP|^2 = (1-t)|TA|^2 + t|TB|^2 - t(1-t)L^2), so min(c_a,c_b)^2 >= R^2 + L^2/4
  // keeps the whole step clear of the tip's bounding sphere (eq. 21 for every point of the step).
  bool step_ok(std::int64_t a, std::int64_t b, double len) const {
    if (!p.edge_check) return true;
    const double m = std::min(c[a], c[b]);
    return m * m >= r2 + 0.25 * len * len;
  }
  // cost = L * (1 + w * max(0, 1 - (c_min - R) / margin)) >= L: the Euclidean heuristic stays admissible
  double step_cost(std::int64_t a, std::int64_t b, double len) const {
    if (p.cost_weight <= 0.0) return len;
    const double m = std::min(c[a], c[b]) - p.radius;
    const double k = 1.0 - m / p.cost_margin;
    return len * (1.0 + p.cost_weight * (k > 0.0 ? (k < 1.0 ? k : 1.0) : 0.0));
  }
  double node_width(std::int64_t i) const { return c[i]; }
  double step_width(std::int64_t a, std::int64_t b, double len) const {
    const double m = std::min(c[a], c[b]);
    if (m <= 0.0) return 0.0;
    if (!p.edge_check) return m;
    const double w2 = m * m - 0.25 * len * len;
    return w2 > 0.0 ? std::sqrt(w2) : 0.0;
  }
};

// Euclidean heuristic scaled by the voxel spacing (eq. 6).
inline double heuristic(const Idx3& a, const Idx3& b, const Vec3& s) {
  return Vec3((a[0] - b[0]) * s[0], (a[1] - b[1]) * s[1], (a[2] - b[2]) * s[2]).norm();
}

struct OpenEntry {
  double f;
  float g;  // tie-break: among equal f, prefer the deeper node (fewer expansions)
  std::uint32_t lo;
  std::uint32_t hi;
  std::int64_t idx() const { return (static_cast<std::int64_t>(hi) << 32) | lo; }
};

template <typename Terrain>
SearchResult astar(const Grid& grid, const Terrain& terrain, const Idx3& start, const Idx3& target) {
  SearchResult res;
  const std::int64_t s = grid.flat(start[0], start[1], start[2]);
  const std::int64_t t = grid.flat(target[0], target[1], target[2]);
  if (!terrain.node_ok(s) || !terrain.node_ok(t)) return res;
  const Neighbourhood nb(grid.spacing);
  BlockStore<double> store(grid, std::numeric_limits<double>::infinity());
  auto worse = [](const OpenEntry& a, const OpenEntry& b) { return a.f > b.f || (a.f == b.f && a.g < b.g); };
  std::vector<OpenEntry> open;
  auto push = [&](std::int64_t i, double g, double f) {
    open.push_back({f, static_cast<float>(g), static_cast<std::uint32_t>(i & 0xffffffffu),
                    static_cast<std::uint32_t>(i >> 32)});
    std::push_heap(open.begin(), open.end(), worse);
    ++res.pushed;
  };
  int off;
  store.at(start[0], start[1], start[2], off).value[off] = 0.0;
  push(s, 0.0, heuristic(start, target, grid.spacing));  // eq. 7 at the start: f = 0 + h
  std::size_t peak_open = 1;
  while (!open.empty()) {
    peak_open = std::max(peak_open, open.size());
    std::pop_heap(open.begin(), open.end(), worse);
    const OpenEntry e = open.back();
    open.pop_back();
    const std::int64_t i = e.idx();
    const Idx3 c = grid.unflat(i);
    auto& blk = store.at(c[0], c[1], c[2], off);
    if (blk.state[off] & 0x80) continue;  // stale entry (lazy deletion)
    blk.state[off] |= 0x80;               // closed list
    const double g = blk.value[off];
    ++res.expanded;
    if (i == t) {
      res.found = true;
      res.cost = g;
      break;
    }
    for (int k = 0; k < 26; ++k) {
      const std::int64_t z = c[0] + nb.d[k][0], y = c[1] + nb.d[k][1], x = c[2] + nb.d[k][2];
      if (!grid.inside(z, y, x)) continue;
      const std::int64_t j = grid.flat(z, y, x);
      if (!terrain.node_ok(j) || !terrain.step_ok(i, j, nb.length[k])) continue;
      int o2;
      auto& b2 = store.at(z, y, x, o2);
      if (b2.state[o2] & 0x80) continue;
      const double g2 = g + terrain.step_cost(i, j, nb.length[k]);
      if (g2 < b2.value[o2]) {
        b2.value[o2] = g2;
        b2.state[o2] = static_cast<std::uint8_t>(k + 1);
        push(j, g2, g2 + heuristic({z, y, x}, target, grid.spacing));
      }
    }
  }
  res.peak_bytes = store.bytes() + peak_open * sizeof(OpenEntry);
  if (res.found) {
    for (std::int64_t i = t;;) {
      res.path.push_back(i);
      if (i == s) break;
      const Idx3 c = grid.unflat(i);
      const int k = (store.at(c[0], c[1], c[2], off).state[off] & 0x1f) - 1;
      i = grid.flat(c[0] - nb.d[k][0], c[1] - nb.d[k][1], c[2] - nb.d[k][2]);
    }
    std::reverse(res.path.begin(), res.path.end());
  }
  return res;
}

struct WidestResult {
  bool connected = false;
  double width = 0.0;              // the largest r for which a path with every node/step of width >= r exists
  std::vector<std::int64_t> path;  // a path achieving it, start to target
  std::int64_t expanded = 0;
  std::size_t peak_bytes = 0;
};

// Widest (bottleneck, maximin) path: Dijkstra with max-min in place of plus. The width of a step is the
// largest tip radius that passes it; the answer is the widest endoscope that can go from start to target.
template <typename Terrain>
WidestResult widest_path(const Grid& grid, const Terrain& terrain, const Idx3& start, const Idx3& target) {
  WidestResult res;
  const std::int64_t s = grid.flat(start[0], start[1], start[2]);
  const std::int64_t t = grid.flat(target[0], target[1], target[2]);
  if (terrain.node_width(s) <= 0.0 || terrain.node_width(t) <= 0.0) return res;
  const Neighbourhood nb(grid.spacing);
  BlockStore<float> store(grid, -1.0f);
  struct Entry {
    float w;
    std::uint32_t lo, hi;
  };
  auto less = [](const Entry& a, const Entry& b) { return a.w < b.w; };
  std::vector<Entry> open;
  int off;
  const float w0 = static_cast<float>(std::min(terrain.node_width(s), terrain.node_width(t)));
  store.at(start[0], start[1], start[2], off).value[off] = w0;
  open.push_back({w0, static_cast<std::uint32_t>(s & 0xffffffffu), static_cast<std::uint32_t>(s >> 32)});
  std::size_t peak_open = 1;
  while (!open.empty()) {
    peak_open = std::max(peak_open, open.size());
    std::pop_heap(open.begin(), open.end(), less);
    const Entry e = open.back();
    open.pop_back();
    const std::int64_t i = (static_cast<std::int64_t>(e.hi) << 32) | e.lo;
    const Idx3 c = grid.unflat(i);
    auto& blk = store.at(c[0], c[1], c[2], off);
    if (blk.state[off] & 0x80) continue;
    blk.state[off] |= 0x80;
    ++res.expanded;
    const float w = blk.value[off];
    if (i == t) {
      res.connected = true;
      res.width = w;
      break;
    }
    for (int k = 0; k < 26; ++k) {
      const std::int64_t z = c[0] + nb.d[k][0], y = c[1] + nb.d[k][1], x = c[2] + nb.d[k][2];
      if (!grid.inside(z, y, x)) continue;
      const std::int64_t j = grid.flat(z, y, x);
      const float sw = static_cast<float>(terrain.step_width(i, j, nb.length[k]));
      if (sw <= 0.0f) continue;
      const float w2 = std::min(w, sw);
      int o2;
      auto& b2 = store.at(z, y, x, o2);
      if ((b2.state[o2] & 0x80) || w2 <= b2.value[o2]) continue;
      b2.value[o2] = w2;
      b2.state[o2] = static_cast<std::uint8_t>(k + 1);
      open.push_back({w2, static_cast<std::uint32_t>(j & 0xffffffffu), static_cast<std::uint32_t>(j >> 32)});
      std::push_heap(open.begin(), open.end(), less);
    }
  }
  res.peak_bytes = store.bytes() + peak_open * sizeof(Entry);
  if (res.connected) {
    for (std::int64_t i = t;;) {
      res.path.push_back(i);
      if (i == s) break;
      const Idx3 c = grid.unflat(i);
      const int k = (store.at(c[0], c[1], c[2], off).state[off] & 0x1f) - 1;
      i = grid.flat(c[0] - nb.d[k][0], c[1] - nb.d[k][1], c[2] - nb.d[k][2]);
    }
    std::reverse(res.path.begin(), res.path.end());
  }
  return res;
}

}  // namespace raess
