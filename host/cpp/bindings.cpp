// Python bindings of the grid search core (nanobind): raess.planning._grid_search.
// Arrays are shared with numpy without copying (C-contiguous, exact dtype: .noconvert()); the searches run
// with the GIL released so other Python threads keep running.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/tuple.h>
#include <nanobind/stl/vector.h>

#include "grid_search.hpp"

namespace nb = nanobind;
using namespace nb::literals;

namespace {

template <typename T>
using Volume = nb::ndarray<const T, nb::ndim<3>, nb::c_contig, nb::device::cpu>;

raess::Grid make_grid(std::size_t nz, std::size_t ny, std::size_t nx, const std::tuple<double, double, double>& sp) {
  raess::Grid g{static_cast<std::int64_t>(nz), static_cast<std::int64_t>(ny), static_cast<std::int64_t>(nx),
                raess::Vec3(std::get<0>(sp), std::get<1>(sp), std::get<2>(sp))};
  if (!(g.spacing.array() > 0.0).all() || !g.spacing.allFinite())
    throw nb::value_error("spacing must be three positive finite numbers (mm)");
  if (g.size() == 0) throw nb::value_error("the volume is empty");
  if (g.size() >= (std::int64_t{1} << 62)) throw nb::value_error("the volume is too large");
  return g;
}

raess::Idx3 voxel(const raess::Grid& g, const std::tuple<std::int64_t, std::int64_t, std::int64_t>& v,
                  const char* what) {
  raess::Idx3 i{std::get<0>(v), std::get<1>(v), std::get<2>(v)};
  if (!g.inside(i[0], i[1], i[2]))
    throw nb::index_error((std::string(what) + " voxel (z, y, x) = (" + std::to_string(i[0]) + ", " +
                           std::to_string(i[1]) + ", " + std::to_string(i[2]) + ") is outside the volume")
                              .c_str());
  return i;
}

nb::dict to_dict(const raess::SearchResult& r) {
  nb::dict d;
  d["found"] = r.found;
  d["cost"] = r.cost;
  d["path"] = r.path;
  d["expanded"] = r.expanded;
  d["pushed"] = r.pushed;
  d["peak_bytes"] = r.peak_bytes;
  return d;
}

nb::dict to_dict(const raess::WidestResult& r) {
  nb::dict d;
  d["connected"] = r.connected;
  d["width"] = r.width;
  d["path"] = r.path;
  d["expanded"] = r.expanded;
  d["peak_bytes"] = r.peak_bytes;
  return d;
}

using V3 = std::tuple<std::int64_t, std::int64_t, std::int64_t>;
using S3 = std::tuple<double, double, double>;

nb::dict astar_mask(Volume<std::uint8_t> free, S3 spacing, V3 start, V3 target) {
  const auto g = make_grid(free.shape(0), free.shape(1), free.shape(2), spacing);
  const auto s = voxel(g, start, "start"), t = voxel(g, target, "target");
  raess::SearchResult r;
  {
    nb::gil_scoped_release release;
    r = raess::astar(g, raess::MaskTerrain{free.data()}, s, t);
  }
  return to_dict(r);
}

raess::SearchParams params(double radius, bool edge_check, double weight, double margin) {
  if (!(radius >= 0.0)) throw nb::value_error("radius must be >= 0");
  if (!(weight >= 0.0)) throw nb::value_error("cost_weight must be >= 0 (a negative cost breaks optimality)");
  if (!(margin > 0.0)) throw nb::value_error("cost_margin must be > 0");
  return {radius, edge_check, weight, margin};
}

nb::dict astar_clearance(Volume<float> clearance, S3 spacing, V3 start, V3 target, double radius, bool edge_check,
                         double cost_weight, double cost_margin) {
  const auto g = make_grid(clearance.shape(0), clearance.shape(1), clearance.shape(2), spacing);
  const auto s = voxel(g, start, "start"), t = voxel(g, target, "target");
  const raess::ClearanceTerrain terrain(clearance.data(), params(radius, edge_check, cost_weight, cost_margin));
  raess::SearchResult r;
  {
    nb::gil_scoped_release release;
    r = raess::astar(g, terrain, s, t);
  }
  return to_dict(r);
}

nb::dict widest_clearance(Volume<float> clearance, S3 spacing, V3 start, V3 target, bool edge_check) {
  const auto g = make_grid(clearance.shape(0), clearance.shape(1), clearance.shape(2), spacing);
  const auto s = voxel(g, start, "start"), t = voxel(g, target, "target");
  const raess::ClearanceTerrain terrain(clearance.data(), params(0.0, edge_check, 0.0, 1.0));
  raess::WidestResult r;
  {
    nb::gil_scoped_release release;
    r = raess::widest_path(g, terrain, s, t);
  }
  return to_dict(r);
}

double heuristic(V3 a, V3 b, S3 spacing) {
  return raess::heuristic({std::get<0>(a), std::get<1>(a), std::get<2>(a)},
                          {std::get<0>(b), std::get<1>(b), std::get<2>(b)},
                          raess::Vec3(std::get<0>(spacing), std::get<1>(spacing), std::get<2>(spacing)));
}

}  // namespace

NB_MODULE(_grid_search, m) {
  m.doc() = "A* (paper 2 eqs. 2-7) and widest-path search on voxel grids, in C++17/Eigen";
  m.attr("BACKEND") = "c++";
  m.def("astar_mask", &astar_mask, "free"_a.noconvert(), "spacing"_a, "start"_a, "target"_a,
        "A* on a binary grid (nonzero = free); spacing and voxels in (z, y, x) order.");
  m.def("astar_clearance", &astar_clearance, "clearance"_a.noconvert(), "spacing"_a, "start"_a, "target"_a,
        "radius"_a, "edge_check"_a, "cost_weight"_a, "cost_margin"_a,
        "A* where the tip of the given radius fits (clearance field in mm, 0 in tissue).");
  m.def("widest_clearance", &widest_clearance, "clearance"_a.noconvert(), "spacing"_a, "start"_a, "target"_a,
        "edge_check"_a, "Widest (bottleneck) path: the largest tip radius that can pass.");
  m.def("heuristic", &heuristic, "a"_a, "b"_a, "spacing"_a, "The A* heuristic h (eq. 6) between two voxels.");
}
