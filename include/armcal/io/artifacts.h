// Artifact files (YAML, DESIGN.md §2): calibrated lengths between seats.
//
//   lengths:
//     - {from: A, to: B, length_mm: 500.0123, sigma_mm: 0.001}
//
// Rules: `lengths` is a non-empty list; each entry has from, to (distinct,
// non-empty seat names), length_mm > 0 and sigma_mm > 0 (finite numbers);
// unknown keys warn. With `known_seats`, a seat not among them is an error
// naming file:line:column.
//
// Thread safety: reentrant.
//
//   auto lengths = armcal::io::LoadArtifacts("artifacts.yaml", &seats);
#pragma once

#include <Eigen/Core>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "armcal/data/observations.h"
#include "armcal/io/input_error.h"

namespace armcal::io {

std::vector<ArtifactLength> LoadArtifacts(const std::string& path,
                                          const std::set<std::string>* known_seats = nullptr,
                                          std::vector<std::string>* warnings = nullptr);

std::vector<ArtifactLength> ParseArtifacts(const std::string& yaml_text, const std::string& source,
                                           const std::set<std::string>* known_seats = nullptr,
                                           std::vector<std::string>* warnings = nullptr);

/// Where a seat's name stands in its file (1-based), for messages about the
/// seat rather than its syntax: one out of the arm's reach, say.
struct SeatPlace {
  int line = 0;
  int column = 0;
};

/// Seat positions (YAML, for armcal_simulate and armcal_plan):
/// `seats: {A: [x, y, z], ...}` in mm; names non-empty, coordinates finite.
/// With `places`, where each seat is named.
std::map<std::string, Eigen::Vector3d> LoadSeatPositions(
    const std::string& path, std::map<std::string, SeatPlace>* places = nullptr);
std::map<std::string, Eigen::Vector3d> ParseSeatPositions(
    const std::string& yaml_text, const std::string& source,
    std::map<std::string, SeatPlace>* places = nullptr);

/// "seat A at (600, 300, 100) mm": how messages name a seat.
std::string DescribeSeat(const std::string& name, const Eigen::Vector3d& position_mm);

/// An InputError about seat `seat` of `path`, at its place when known.
InputError SeatError(const std::string& path, const std::map<std::string, SeatPlace>& places,
                     const std::string& seat, const std::string& message);

}  // namespace armcal::io
