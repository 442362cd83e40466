// Precompiled header for the library, CLI and tests: the LibTorch headers dominate build time
// on small machines, so they are parsed once. Only stable third-party headers belong here.
#pragma once
#include <torch/torch.h>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>
