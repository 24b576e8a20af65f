// BIT-VO's options by name (bitvo/option_table.hpp): each key sets the field
// it names and no other, values are parsed whole, and bad assignments are
// refused naming them.
#include <catch2/catch.hpp>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "bitvo/option_table.hpp"

namespace {

std::vector<std::string> lines(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

std::string error_of(const std::string& assignment) {
  bitvo::OdometryOptions o;
  try {
    bitvo::set_option(o, assignment);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST_CASE("bitvo options: a key sets the field it names") {
  bitvo::OdometryOptions o;
  bitvo::set_option(o, "ba_window=25");
  bitvo::set_option(o, "ba.max_iterations=7");
  bitvo::set_option(o, " match.radius_px = 3.5 ");
  bitvo::set_option(o, "match.ratio_test=false");
  bitvo::set_option(o, "track_match.mutual_best=1");
  bitvo::set_option(o, "pose.huber_px=1e0");
  bitvo::set_option(o, "init.min_matches=-3");  // the range is validate()'s job
  REQUIRE(o.ba_window == 25);
  REQUIRE(o.ba.max_iterations == 7);
  REQUIRE(o.match.radius_px == 3.5);
  REQUIRE_FALSE(o.match.ratio_test);
  REQUIRE(o.track_match.mutual_best);
  REQUIRE(o.pose.huber_px == 1.0);
  REQUIRE(o.init.min_matches == -3);
  REQUIRE_THROWS_AS(o.validate(), std::invalid_argument);
  // Untouched fields keep their defaults.
  const bitvo::OdometryOptions d;
  REQUIRE(o.kf_max_frames == d.kf_max_frames);
  REQUIRE(o.track_match.radius_px == d.track_match.radius_px);
  REQUIRE(o.ba.huber_px == d.ba.huber_px);
}

TEST_CASE("bitvo options: every key changes its own line of the listing and no other") {
  const std::vector<std::string> keys = bitvo::option_keys();
  REQUIRE(keys.size() > 50);
  REQUIRE(std::set<std::string>(keys.begin(), keys.end()).size() == keys.size());
  const bitvo::OdometryOptions d;
  const std::vector<std::string> base = lines(bitvo::describe_options(d));
  REQUIRE(base.size() == keys.size());
  REQUIRE(base[0] == keys[0] + " = " + (d.descriptor.rotation_invariant ? "true" : "false"));
  for (size_t k = 0; k < keys.size(); ++k) {
    bitvo::OdometryOptions o;
    // 7 is a valid text for ints and reals; bools flip and the solver changes instead.
    const bool is_bool = base[k].ends_with("= true") || base[k].ends_with("= false");
    const bool is_solver = keys[k] == "ba.linear_solver";
    const std::string value = is_solver ? "dense_schur"
                              : is_bool ? (base[k].ends_with("true") ? "false" : "true")
                                        : (base[k].ends_with("= 7") ? "8" : "7");
    bitvo::set_option(o, keys[k] + "=" + value);
    const std::vector<std::string> now = lines(bitvo::describe_options(o));
    REQUIRE(now.size() == base.size());
    for (size_t j = 0; j < now.size(); ++j) {
      INFO("set " << keys[k] << ", line " << j);
      if (j == k)
        REQUIRE(now[j] == keys[k] + " = " + value);
      else
        REQUIRE(now[j] == base[j]);
    }
  }
}

TEST_CASE("bitvo options: the listing shows the defaults the headers document") {
  const std::string s = bitvo::describe_options(bitvo::OdometryOptions{});
  REQUIRE(s.find("\nba_window = 12\n") != std::string::npos);
  REQUIRE(s.find("\nba.max_iterations = 5\n") != std::string::npos);  // OdometryOptions' own, not BAOptions' 10
  REQUIRE(s.find("\ntrack_match.radius_px = 1.5\n") != std::string::npos);
  REQUIRE(s.find("\nmatch.ratio_test = true\n") != std::string::npos);
  REQUIRE(s.find("\ntriangulation.min_parallax_deg = 0.5\n") != std::string::npos);
  REQUIRE(s.find("\nba.linear_solver = native\n") != std::string::npos);
}

TEST_CASE("bitvo options: the bundle adjustment's solver by name") {
  bitvo::OdometryOptions o;
  REQUIRE(o.ba.linear_solver == bitvo::BALinearSolver::Native);
  bitvo::set_option(o, "ba.linear_solver=dense_schur");
  REQUIRE(o.ba.linear_solver == bitvo::BALinearSolver::DenseSchur);
  bitvo::set_option(o, "ba.linear_solver = sparse_schur");
  REQUIRE(o.ba.linear_solver == bitvo::BALinearSolver::SparseSchur);
  bitvo::set_option(o, "ba.linear_solver=native");
  REQUIRE(o.ba.linear_solver == bitvo::BALinearSolver::Native);
  for (const char* bad : {"ba.linear_solver=ceres", "ba.linear_solver=Native", "ba.linear_solver=1"}) {
    INFO(bad);
    const std::string e = error_of(bad);
    REQUIRE(e.find(bad) != std::string::npos);
    REQUIRE(e.find("expected one of native dense_schur sparse_schur") != std::string::npos);
  }
}

TEST_CASE("bitvo options: bad assignments are refused naming them") {
  REQUIRE(error_of("ba_windw=3").find("unknown BIT-VO option 'ba_windw'") != std::string::npos);
  REQUIRE(error_of("ba_windw=3").find("ba_window") != std::string::npos);  // the known keys are listed
  REQUIRE(error_of("ba_window").find("expected KEY=VALUE") != std::string::npos);
  REQUIRE(error_of("ba_window=").find("no value") != std::string::npos);
  for (const char* bad : {"ba_window=12x", "ba_window=2.5", "ba_window=99999999999", "ba_window= 1 2"}) {
    INFO(bad);
    REQUIRE(error_of(bad).find("whole number") != std::string::npos);
    REQUIRE(error_of(bad).find(bad) != std::string::npos);
  }
  for (const char* bad : {"pose.huber_px=nan", "pose.huber_px=inf", "pose.huber_px=1e999", "pose.huber_px=2px", "pose.huber_px=0x"}) {
    INFO(bad);
    REQUIRE(error_of(bad).find("finite number") != std::string::npos);
  }
  REQUIRE(error_of("match.ratio_test=yes").find("true, false, 1 or 0") != std::string::npos);
  // A refused assignment changes nothing.
  bitvo::OdometryOptions o;
  REQUIRE_THROWS(bitvo::set_option(o, "ba_window=3q"));
  REQUIRE(o.ba_window == bitvo::OdometryOptions{}.ba_window);
}

TEST_CASE("bitvo options: the starving promotion angles must lie within the normal one") {
  bitvo::OdometryOptions o;
  REQUIRE_NOTHROW(o.validate());
  o.gyro_starving_parallax_deg = o.new_point_min_parallax_deg;  // the upper end is allowed
  REQUIRE_NOTHROW(o.validate());
  o.gyro_starving_parallax_deg = 1.01 * o.new_point_min_parallax_deg;
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("gyro_starving_parallax_deg"));
  o.gyro_starving_parallax_deg = 0.0;
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("gyro_starving_parallax_deg"));
  o = bitvo::OdometryOptions{};
  o.starving_parallax_deg = -1.0;
  REQUIRE_THROWS_WITH(o.validate(), Catch::Contains("starving_parallax_deg"));
}
