#include "emloc/core/map_proto_convert.h"

#include <algorithm>
#include <climits>
#include <cstring>

namespace emloc::core {
namespace {

bool Fail(std::string* error, const std::string& message) {
  if (error != nullptr) *error = message;
  return false;
}

}  // namespace

void ToProto(const Rigid3d& t, proto::Rigid3d* out) {
  out->set_qw(t.rotation.w());
  out->set_qx(t.rotation.x());
  out->set_qy(t.rotation.y());
  out->set_qz(t.rotation.z());
  out->set_tx(t.translation.x());
  out->set_ty(t.translation.y());
  out->set_tz(t.translation.z());
}

Rigid3d FromProto(const proto::Rigid3d& t) {
  return Rigid3d(Eigen::Quaterniond(t.qw(), t.qx(), t.qy(), t.qz()),
                 Eigen::Vector3d(t.tx(), t.ty(), t.tz()));
}

void ToProto(const MapMetadata& m, proto::Metadata* out) {
  out->set_format_version(m.format_version);
  out->set_units(m.units);
  out->set_frame_conventions(m.frame_conventions);
  out->set_scale_source(static_cast<proto::ScaleSource>(m.scale_source));
  out->set_scale_factor(m.scale_factor);
  out->set_scale_sigma(m.scale_sigma);
  proto::Provenance* p = out->mutable_provenance();
  p->set_tool(m.provenance.tool);
  p->set_tool_version(m.provenance.tool_version);
  p->set_command(m.provenance.command);
  p->set_created_unix_ns(m.provenance.created.nanoseconds());
  for (const std::string& trace : m.provenance.source_traces) p->add_source_traces(trace);
  for (const DroppedCamera& d : m.provenance.dropped_cameras) {
    proto::DroppedCamera* pd = p->add_dropped_cameras();
    pd->set_image_name(d.image_name);
    pd->set_reason(d.reason);
  }
  out->set_kind(static_cast<proto::MapKind>(m.kind));
  if (const auto& f = m.fingerprint_settings) {
    proto::FingerprintSettings* pf = out->mutable_fingerprint_settings();
    pf->set_wifi_max_staleness_ns(f->wifi_max_staleness_ns);
    pf->set_wifi_min_variance_db2(f->wifi_min_variance_db2);
    pf->set_wifi_min_rssi_dbm(f->wifi_min_rssi_dbm);
    pf->set_magnetic_length(f->magnetic_length);
    pf->set_magnetic_spacing(f->magnetic_spacing);
    pf->set_magnetic_min_samples(f->magnetic_min_samples);
    pf->set_magnetic_subtract_mean(f->magnetic_subtract_mean);
  }
}

MapMetadata FromProto(const proto::Metadata& m) {
  MapMetadata out;
  out.format_version = m.format_version();
  out.units = m.units();
  out.frame_conventions = m.frame_conventions();
  out.scale_source = static_cast<ScaleSource>(m.scale_source());
  out.scale_factor = m.scale_factor();
  out.scale_sigma = m.scale_sigma();  // 0 in older files
  out.provenance.tool = m.provenance().tool();
  out.provenance.tool_version = m.provenance().tool_version();
  out.provenance.command = m.provenance().command();
  out.provenance.created = Timestamp(m.provenance().created_unix_ns());
  out.provenance.source_traces.assign(m.provenance().source_traces().begin(),
                                      m.provenance().source_traces().end());
  for (const proto::DroppedCamera& d : m.provenance().dropped_cameras()) {
    out.provenance.dropped_cameras.push_back({d.image_name(), d.reason()});
  }
  out.kind = static_cast<MapKind>(m.kind());  // ValidateMetadata refuses an unknown kind
  if (m.has_fingerprint_settings()) {
    const proto::FingerprintSettings& pf = m.fingerprint_settings();
    out.fingerprint_settings = FingerprintSettings{pf.wifi_max_staleness_ns(), pf.wifi_min_variance_db2(),
                                                   pf.wifi_min_rssi_dbm(),     pf.magnetic_length(),
                                                   pf.magnetic_spacing(),      pf.magnetic_min_samples(),
                                                   pf.magnetic_subtract_mean()};
  }
  return out;
}

void ToProto(const MapHeaderData& h, proto::Header* out) {
  ToProto(h.metadata, out->mutable_metadata());
  for (const Camera& c : h.cameras) {
    proto::Camera* pc = out->add_cameras();
    pc->set_camera_id(c.camera_id);
    pc->set_model_id(static_cast<uint32_t>(c.model));
    pc->set_width(c.width);
    pc->set_height(c.height);
    for (double p : c.params) pc->add_params(p);
  }
  for (const Trace& t : h.traces) {
    proto::Trace* pt = out->add_traces();
    pt->set_trace_id(t.trace_id);
    pt->set_name(t.name);
    pt->set_has_images(t.has_images);
    pt->set_has_imu(t.has_imu);
    pt->set_has_wifi(t.has_wifi);
    pt->set_has_magnetic(t.has_magnetic);
  }
  for (const Model& m : h.models) {
    proto::Model* pm = out->add_models();
    pm->set_model_id(m.model_id);
    pm->set_name(m.name);
  }
  out->set_num_nodes(h.num_nodes);
  out->set_num_points(h.num_points);
  out->set_num_edges(h.num_edges);
  out->set_num_fingerprints(h.num_fingerprints);
}

bool FromProto(const proto::Header& h, MapHeaderData* out, std::string* error) {
  out->metadata = FromProto(h.metadata());
  out->cameras.clear();
  for (const proto::Camera& pc : h.cameras()) {
    Camera c;
    c.camera_id = pc.camera_id();
    const auto model =
        CameraModelFromId(static_cast<int>(std::min<uint32_t>(pc.model_id(), INT_MAX)));
    if (!model) {
      return Fail(error, "camera " + std::to_string(pc.camera_id()) + ": unknown model id " +
                             std::to_string(pc.model_id()));
    }
    c.model = *model;
    c.width = pc.width();
    c.height = pc.height();
    c.params.assign(pc.params().begin(), pc.params().end());
    out->cameras.push_back(std::move(c));
  }
  out->traces.clear();
  for (const proto::Trace& pt : h.traces()) {
    Trace t;
    t.trace_id = pt.trace_id();
    t.name = pt.name();
    t.has_images = pt.has_images();
    t.has_imu = pt.has_imu();
    t.has_wifi = pt.has_wifi();
    t.has_magnetic = pt.has_magnetic();
    out->traces.push_back(std::move(t));
  }
  out->models.clear();
  for (const proto::Model& pm : h.models()) out->models.push_back(Model{pm.model_id(), pm.name()});
  out->num_nodes = h.num_nodes();
  out->num_points = h.num_points();
  out->num_edges = h.num_edges();
  out->num_fingerprints = h.num_fingerprints();
  return true;
}

// Checks a header on its own: metadata, cameras, unique ids.
bool ValidateHeader(const MapHeaderData& h, std::string* error) {
  Map shell;
  shell.metadata = h.metadata;
  shell.cameras = h.cameras;
  shell.traces = h.traces;
  shell.models = h.models;
  return shell.Validate(error);
}

void ToProto(const Node& n, proto::Node* out) {
  out->set_node_id(n.node_id);
  out->set_trace_id(n.trace_id);
  out->set_frame_index(n.frame_index);
  out->set_image_name(n.image_name);
  out->set_timestamp_ns(n.timestamp.nanoseconds());
  out->set_camera_id(n.camera_id);
  ToProto(n.world_from_camera, out->mutable_world_from_camera());
  out->mutable_visible_point_ids()->Add(n.visible_point_ids.begin(), n.visible_point_ids.end());
  out->set_model_id(n.model_id);
}

Node FromProto(const proto::Node& n) {
  Node out;
  out.node_id = n.node_id();
  out.trace_id = n.trace_id();
  out.frame_index = n.frame_index();
  out.image_name = n.image_name();
  out.timestamp = Timestamp(n.timestamp_ns());
  out.camera_id = n.camera_id();
  out.world_from_camera = FromProto(n.world_from_camera());
  out.visible_point_ids.assign(n.visible_point_ids().begin(), n.visible_point_ids().end());
  out.model_id = n.model_id();
  return out;
}

void AppendToBlock(const Point& p, proto::PointBlock* block) {
  const int index = block->point_ids_size();
  block->add_point_ids(p.point_id);
  block->add_xyz_in_world(p.point_in_world.x());
  block->add_xyz_in_world(p.point_in_world.y());
  block->add_xyz_in_world(p.point_in_world.z());
  block->mutable_descriptors()->append(reinterpret_cast<const char*>(p.descriptor.data()),
                                       p.descriptor.size());
  block->add_track_lengths(p.track_length);
  const bool coloured_block = block->has_rgb_size() > 0 || p.rgb.has_value();
  if (p.rgb.has_value() && block->has_rgb_size() == 0) {
    // First coloured point of the block: back-fill the earlier ones as uncoloured.
    for (int i = 0; i < index; ++i) block->add_has_rgb(false);
    block->mutable_rgb()->append(3 * static_cast<size_t>(index), '\0');
  }
  if (coloured_block) {
    block->add_has_rgb(p.rgb.has_value());
    const Rgb rgb = p.rgb.value_or(Rgb{});
    block->mutable_rgb()->push_back(static_cast<char>(rgb.r));
    block->mutable_rgb()->push_back(static_cast<char>(rgb.g));
    block->mutable_rgb()->push_back(static_cast<char>(rgb.b));
  }
}

// Array sizes consistent, ids strictly increasing, at most kMaxPointsPerBlock points.
bool CheckPointBlock(const proto::PointBlock& b, std::string* error) {
  const size_t n = b.point_ids_size();
  if (n > kMaxPointsPerBlock) {
    return Fail(error, std::to_string(n) + " points in one block (limit " +
                           std::to_string(kMaxPointsPerBlock) + ")");
  }
  if (static_cast<size_t>(b.xyz_in_world_size()) != 3 * n) {
    return Fail(error, std::to_string(b.xyz_in_world_size()) + " coordinates for " +
                           std::to_string(n) + " points (expected " + std::to_string(3 * n) + ")");
  }
  if (b.descriptors().size() != kSiftDescriptorSize * n) {
    return Fail(error, "wrong descriptor size: " + std::to_string(b.descriptors().size()) +
                           " descriptor bytes for " + std::to_string(n) + " points (expected " +
                           std::to_string(kSiftDescriptorSize) + " per point)");
  }
  if (static_cast<size_t>(b.track_lengths_size()) != n) {
    return Fail(error, std::to_string(b.track_lengths_size()) + " track lengths for " +
                           std::to_string(n) + " points");
  }
  if (b.has_rgb_size() != 0 &&
      (static_cast<size_t>(b.has_rgb_size()) != n || b.rgb().size() != 3 * n)) {
    return Fail(error, "colour arrays do not match the point count " + std::to_string(n));
  }
  if (b.has_rgb_size() == 0 && !b.rgb().empty()) {
    return Fail(error, "colour bytes without colour flags");
  }
  for (size_t i = 1; i < n; ++i) {
    if (b.point_ids(i) <= b.point_ids(i - 1)) {
      return Fail(error, "point ids not strictly increasing (" +
                             std::to_string(b.point_ids(i - 1)) + " then " +
                             std::to_string(b.point_ids(i)) + ")");
    }
  }
  return true;
}

// Point i of a block that passed CheckPointBlock.
Point PointFromBlock(const proto::PointBlock& b, size_t i) {
  Point p;
  p.point_id = b.point_ids(i);
  p.point_in_world =
      Eigen::Vector3d(b.xyz_in_world(3 * i), b.xyz_in_world(3 * i + 1), b.xyz_in_world(3 * i + 2));
  std::memcpy(p.descriptor.data(), b.descriptors().data() + kSiftDescriptorSize * i,
              kSiftDescriptorSize);
  p.track_length = b.track_lengths(i);
  if (b.has_rgb_size() != 0 && b.has_rgb(i)) {
    const auto* rgb = reinterpret_cast<const uint8_t*>(b.rgb().data()) + 3 * i;
    p.rgb = Rgb{rgb[0], rgb[1], rgb[2]};
  }
  return p;
}

void ToProto(const Edge& e, proto::Edge* out) {
  out->set_edge_id(e.edge_id);
  out->set_from_node_id(e.from_node_id);
  out->set_to_node_id(e.to_node_id);
  ToProto(e.from_from_to, out->mutable_from_from_to());
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) out->add_information(e.information(r, c));
  }
  out->set_kind(static_cast<proto::EdgeKind>(e.kind));
}

bool FromProto(const proto::Edge& e, Edge* out, std::string* error) {
  out->edge_id = e.edge_id();
  out->from_node_id = e.from_node_id();
  out->to_node_id = e.to_node_id();
  out->from_from_to = FromProto(e.from_from_to());
  if (e.information_size() != 36) {
    return Fail(error, "edge " + std::to_string(e.edge_id()) + ": information has " +
                           std::to_string(e.information_size()) + " values (expected 36)");
  }
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 6; ++c) out->information(r, c) = e.information(6 * r + c);
  }
  out->kind = static_cast<EdgeKind>(e.kind());
  return true;
}

void ToProto(const Fingerprint& f, proto::Fingerprint* out) {
  out->set_owner(static_cast<proto::FingerprintOwner>(f.owner));
  out->set_owner_id(f.owner_id);
  for (const WifiMeasurement& w : f.wifi) {
    proto::WifiMeasurement* pw = out->add_wifi();
    pw->set_mac(w.mac);
    pw->set_mean_rssi_dbm(w.mean_rssi_dbm);
    pw->set_std_rssi_dbm(w.std_rssi_dbm);
    pw->set_count(w.count);
  }
  out->mutable_magnetic_ut()->Add(f.magnetic.magnitudes_ut.begin(), f.magnetic.magnitudes_ut.end());
  out->set_magnetic_sample_spacing(f.magnetic.sample_spacing);
  for (const BowEntry& b : f.bow) {
    out->add_bow_word_ids(b.word_id);
    out->add_bow_weights(b.weight);
  }
  out->set_source(static_cast<proto::FingerprintSource>(f.source));
}

bool FromProto(const proto::Fingerprint& f, Fingerprint* out, std::string* error) {
  out->owner = static_cast<FingerprintOwner>(f.owner());
  out->owner_id = f.owner_id();
  const int source = static_cast<int>(f.source());  // unknown in older files
  if (source < 0 || source > static_cast<int>(FingerprintSource::kMeasured)) {
    return Fail(error, "fingerprint of owner " + std::to_string(f.owner_id()) + ": invalid source " +
                           std::to_string(source));
  }
  out->source = static_cast<FingerprintSource>(source);
  out->wifi.clear();
  for (const proto::WifiMeasurement& w : f.wifi()) {
    out->wifi.push_back(WifiMeasurement{w.mac(), w.mean_rssi_dbm(), w.std_rssi_dbm(), w.count()});
  }
  out->magnetic.magnitudes_ut.assign(f.magnetic_ut().begin(), f.magnetic_ut().end());
  out->magnetic.sample_spacing = f.magnetic_sample_spacing();
  if (f.bow_word_ids_size() != f.bow_weights_size()) {
    return Fail(error, "fingerprint of owner " + std::to_string(f.owner_id()) + ": " +
                           std::to_string(f.bow_word_ids_size()) + " BoW words but " +
                           std::to_string(f.bow_weights_size()) + " weights");
  }
  out->bow.clear();
  for (int i = 0; i < f.bow_word_ids_size(); ++i) {
    out->bow.push_back(BowEntry{f.bow_word_ids(i), f.bow_weights(i)});
  }
  return true;
}

}  // namespace emloc::core
