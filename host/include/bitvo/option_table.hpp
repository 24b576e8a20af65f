// BIT-VO's tunable options by name, for tools that set them from text
// (`bitvio vo --bitvo KEY=VALUE`, `bitvio run --bitvo KEY=VALUE`).
//
// A key is the field's path in OdometryOptions as written in C++:
// "ba_window", "ba.max_iterations", "match.radius_px", "init.min_matches".
// Units and valid ranges are those documented on the fields
// (bitvo/odometry.hpp and the option structs it holds). Fields that Odometry
// overrides (the focal lengths of pose, init, triangulation and ba, which come
// from the camera) and the camera itself are not listed.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "bitvo/odometry.hpp"

namespace bitvo {

// Sets one field from "KEY=VALUE" (no spaces needed; surrounding spaces are
// ignored). Integers and reals must be written whole and finite; booleans as
// true/false/1/0; ba.linear_solver as native, dense_schur or sparse_schur. Throws std::invalid_argument naming the assignment: an
// unknown key (with the list of keys), a missing '=' or a malformed value. The
// value's range is not checked here: OdometryOptions::validate() does that.
void set_option(OdometryOptions& o, std::string_view assignment);

// Every key, in declaration order.
std::vector<std::string> option_keys();

// "key = value" lines for every key, with the values in o.
std::string describe_options(const OdometryOptions& o);

}  // namespace bitvo
