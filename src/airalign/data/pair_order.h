// Internal to data/: the official row order (docs/pairuav.md §5) of the scene folders and of the pairs of a split.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "airalign/data/index_cache.h"
#include "airalign/data/pairuav.h"

namespace airalign::data::detail {

// The starter kit's key: (int of the first run of digits, or +inf; the string). Digits compare as numbers of any
// length (leading zeros dropped), as Python ints do.
struct OrderKey {
  std::string_view s;
  std::string_view digits;  // without leading zeros
  bool has_number = false;
};

OrderKey make_order_key(std::string_view s);                   // views into `s`
int compare_order_keys(const OrderKey& a, const OrderKey& b);  // -1, 0, 1

// The group name a scene folder sorts by: its own name; the split folder's ("train", "test") for the scene "."
// (label files directly in the split folder), as the starter kit groups those.
std::string folder_order_name(const std::string& scene, const std::string& split_name);

// Sorts scene folder names into the official order of their group names (ties: by folder name).
void sort_scene_folders(std::vector<std::string>& scenes, const std::string& split_name);

// A pair in the official order: scenes[scene]->pairs[pair], with its (group, file) keys. The keys are views into
// the scene data and the group names given to order_pairs, which must outlive the slots.
struct PairSlot {
  uint32_t scene, pair;
  OrderKey group, file;
};

// Every pair of `scenes` (in folder order) in the official order: by group (group_id, else the folder's group
// name `group_names[s]`), then file (json_id, else the file stem), then folder, then file name.
std::vector<PairSlot> order_pairs(const std::vector<const SceneData*>& scenes,
                                  const std::vector<std::string>& group_names);

// Two pairs with the same (group, file) key have no defined order (possible only through group_id / json_id): an
// Error for the first such pair, or, with `collect`, a duplicate_order_key problem per pair in `out`. The
// messages name the files: split_dir/scene_names[s]/<file>.
void check_order_keys_distinct(const std::vector<PairSlot>& order, const std::vector<const SceneData*>& scenes,
                               const std::string& split_dir, const std::vector<std::string>& scene_names, bool collect,
                               std::vector<Problem>& out);

}  // namespace airalign::data::detail
