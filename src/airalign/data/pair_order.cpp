#include "airalign/data/pair_order.h"

#include <fmt/format.h>

#include <algorithm>
#include <cstddef>

#include "airalign/common/error.h"
#include "airalign/data/folder_listing.h"

namespace airalign::data {

namespace detail {

OrderKey make_order_key(std::string_view s) {
  OrderKey k;
  k.s = s;
  size_t i = 0;
  while (i < s.size() && !(s[i] >= '0' && s[i] <= '9')) ++i;
  if (i == s.size()) return k;
  size_t j = i;
  while (j < s.size() && s[j] >= '0' && s[j] <= '9') ++j;
  while (i < j && s[i] == '0') ++i;
  k.has_number = true;
  k.digits = s.substr(i, j - i);
  return k;
}

int compare_order_keys(const OrderKey& a, const OrderKey& b) {
  if (a.has_number != b.has_number) return a.has_number ? -1 : 1;  // no number = +inf: last
  if (a.has_number) {
    if (a.digits.size() != b.digits.size()) return a.digits.size() < b.digits.size() ? -1 : 1;
    int c = a.digits.compare(b.digits);
    if (c != 0) return c < 0 ? -1 : 1;
  }
  int c = a.s.compare(b.s);  // char_traits<char> compares as unsigned char: code-point order for UTF-8
  return c < 0 ? -1 : (c > 0 ? 1 : 0);
}

std::string folder_order_name(const std::string& scene, const std::string& split_name) {
  return scene == "." ? split_name : scene;
}

void sort_scene_folders(std::vector<std::string>& scenes, const std::string& split_name) {
  std::sort(scenes.begin(), scenes.end(), [&](const std::string& a, const std::string& b) {
    auto ka = folder_order_name(a, split_name), kb = folder_order_name(b, split_name);
    int c = compare_order_keys(make_order_key(ka), make_order_key(kb));
    return c != 0 ? c < 0 : a < b;
  });
}

std::vector<PairSlot> order_pairs(const std::vector<const SceneData*>& scenes,
                                  const std::vector<std::string>& group_names) {
  const size_t n = scenes.size();
  size_t total = 0;
  for (const SceneData* d : scenes) total += d->pairs.size();
  std::vector<PairSlot> slots;
  slots.reserve(total);
  for (size_t s = 0; s < n; ++s) {
    const SceneData& d = *scenes[s];
    for (size_t k = 0; k < d.pairs.size(); ++k) {
      const ScenePair& p = d.pairs[k];
      std::string_view stem(p.file.data(), p.file.size() - 5);  // without ".json"
      slots.push_back({static_cast<uint32_t>(s), static_cast<uint32_t>(k),
                       make_order_key(p.group_id != kNoId ? std::string_view(d.ids[p.group_id]) : group_names[s]),
                       make_order_key(p.json_id != kNoId ? std::string_view(d.ids[p.json_id]) : stem)});
    }
  }
  auto slot_less = [&](const PairSlot& a, const PairSlot& b) {
    int c = compare_order_keys(a.group, b.group);
    if (c != 0) return c < 0;
    c = compare_order_keys(a.file, b.file);
    if (c != 0) return c < 0;
    if (a.scene != b.scene) return a.scene < b.scene;  // scenes are in folder order already
    return scenes[a.scene]->pairs[a.pair].file < scenes[b.scene]->pairs[b.pair].file;
  };
  // Without group_id/json_id and with distinct group names, the scenes are already in order and each scene's
  // slots are contiguous: sorting scene by scene gives the same order as one global sort, for less work.
  bool overrides = false;
  for (const SceneData* d : scenes)
    for (const auto& p : d->pairs) overrides = overrides || p.group_id != kNoId || p.json_id != kNoId;
  bool distinct = true;
  for (size_t s = 1; s < n; ++s) distinct = distinct && group_names[s] != group_names[s - 1];
  if (overrides || !distinct) {
    std::sort(slots.begin(), slots.end(), slot_less);
  } else {
    for (size_t b = 0; b < slots.size();) {
      size_t e = b;
      while (e < slots.size() && slots[e].scene == slots[b].scene) ++e;
      std::sort(slots.begin() + static_cast<std::ptrdiff_t>(b), slots.begin() + static_cast<std::ptrdiff_t>(e),
                slot_less);
      b = e;
    }
  }
  return slots;
}

void check_order_keys_distinct(const std::vector<PairSlot>& order, const std::vector<const SceneData*>& scenes,
                               const std::string& split_dir, const std::vector<std::string>& scene_names, bool collect,
                               std::vector<Problem>& out) {
  for (size_t i = 1; i < order.size(); ++i) {
    const PairSlot& a = order[i - 1];
    const PairSlot& b = order[i];
    if (a.group.s == b.group.s && a.file.s == b.file.s) {
      std::string fa = scene_folder(split_dir, scene_names[a.scene]) + "/" + scenes[a.scene]->pairs[a.pair].file;
      std::string fb = scene_folder(split_dir, scene_names[b.scene]) + "/" + scenes[b.scene]->pairs[b.pair].file;
      std::string msg = fmt::format(
          "{}: same row-order key (group \"{}\", file \"{}\") as {}: the order of the two rows is undefined "
          "(docs/pairuav.md §5; check group_id / json_id)",
          fb, std::string(b.group.s), std::string(b.file.s), fa);
      if (!collect) throw Error(msg);
      out.push_back({Problem::Severity::Error, "duplicate_order_key", fb, msg});
    }
  }
}

}  // namespace detail

bool official_key_less(const std::string& a, const std::string& b) {
  return detail::compare_order_keys(detail::make_order_key(a), detail::make_order_key(b)) < 0;
}

}  // namespace airalign::data
