#pragma once

// Conversions between the map model (map.h) and the protobuf messages of the map file
// (idl/map/emloc_map.proto). Internal to the map I/O (map_io.cc); other modules use map_io.h.
// FromProto functions check only what the message format cannot express (enum ranges, array
// sizes); value checks (finite numbers, unit quaternions, references) are map.h's Validate*.

#include <cstddef>
#include <string>

#include "emloc/core/map.h"
#include "emloc/core/map_io.h"
#include "idl/map/emloc_map.pb.h"

namespace emloc::core {

void ToProto(const Rigid3d& t, proto::Rigid3d* out);
Rigid3d FromProto(const proto::Rigid3d& t);

void ToProto(const MapMetadata& m, proto::Metadata* out);
MapMetadata FromProto(const proto::Metadata& m);

void ToProto(const MapHeaderData& h, proto::Header* out);
bool FromProto(const proto::Header& h, MapHeaderData* out, std::string* error);
// A header on its own: metadata, cameras, unique ids of cameras, traces and models.
bool ValidateHeader(const MapHeaderData& h, std::string* error);

void ToProto(const Node& n, proto::Node* out);
Node FromProto(const proto::Node& n);

// Appends one point to a columnar block (colour arrays appear with the first coloured point).
void AppendToBlock(const Point& p, proto::PointBlock* block);
// Array sizes consistent (3 coordinates, 128 descriptor bytes, one track length per point,
// colours all or none), ids strictly increasing, at most kMaxPointsPerBlock points.
bool CheckPointBlock(const proto::PointBlock& b, std::string* error);
// Point i of a block whose array sizes are consistent.
Point PointFromBlock(const proto::PointBlock& b, size_t i);

void ToProto(const Edge& e, proto::Edge* out);
bool FromProto(const proto::Edge& e, Edge* out, std::string* error);

void ToProto(const Fingerprint& f, proto::Fingerprint* out);
bool FromProto(const proto::Fingerprint& f, Fingerprint* out, std::string* error);

}  // namespace emloc::core
