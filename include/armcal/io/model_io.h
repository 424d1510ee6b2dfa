// Model files (YAML, DESIGN.md §2): load with full validation, save in the
// same schema so that a saved model loads back unchanged (values are written
// with 12 decimals: exact to 1e-12 mm / 1e-12 deg).
//
//   std::vector<std::string> warnings;
//   armcal::ArmModel arm = armcal::io::LoadModel("arm.yaml", &warnings);
//   armcal::io::SaveModel(arm, "out/calibrated_model.yaml");
//
// Thread safety: reentrant; concurrent loads and saves of different files are safe.
#pragma once

#include <string>
#include <vector>

#include "armcal/kinematics/arm_model.h"

namespace armcal::io {

/// Reads and validates a model file. Throws InputError naming file:line:column
/// for any problem; unknown keys add a warning (when warnings is not null).
ArmModel LoadModel(const std::string& path, std::vector<std::string>* warnings = nullptr);

/// The same for YAML text; `source` names it in messages.
ArmModel ParseModel(const std::string& yaml_text, const std::string& source,
                    std::vector<std::string>* warnings = nullptr);

/// The model as YAML text in the schema LoadModel reads. `comment` lines (may
/// be empty) are written first, each prefixed with "# ".
std::string ModelToYaml(const ArmModel& model, const std::string& comment = "");

/// Writes ModelToYaml to `path` atomically (temporary file, then rename).
void SaveModel(const ArmModel& model, const std::string& path, const std::string& comment = "");

}  // namespace armcal::io
