//! Schema texts the writer stores so that Foxglove Studio and the `ros2 bag` tools can open
//! captures: the ROS 2 `.msg` definition of `sensor_msgs/msg/Image` (dependencies appended in the
//! `====` separated form) and JSON schemas of the JSON channels.

/// `sensor_msgs/msg/Image` with `std_msgs/Header` and `builtin_interfaces/Time` appended.
pub const IMAGE_MSG_DEF: &str = "\
# This message contains an uncompressed image
# (0, 0) is at top-left corner of image

std_msgs/Header header # Header timestamp should be acquisition time of image
uint32 height                # image height, that is, number of rows
uint32 width                 # image width, that is, number of columns
string encoding       # Encoding of pixels -- channel meaning, ordering, size
uint8 is_bigendian    # is this data bigendian?
uint32 step           # Full row length in bytes
uint8[] data          # actual matrix data, size is (step * rows)

================================================================================
MSG: std_msgs/Header
# Standard metadata for higher-level stamped data types.
builtin_interfaces/Time stamp
string frame_id

================================================================================
MSG: builtin_interfaces/Time
int32 sec
uint32 nanosec
";

/// The schema name of the overlay channel.
pub const IMAGE_ANNOTATIONS_SCHEMA_NAME: &str = "foxglove.ImageAnnotations";

/// JSON schema of `foxglove.ImageAnnotations` (circles, points, texts on a 2D image).
pub const IMAGE_ANNOTATIONS_JSONSCHEMA: &str = r##"{
  "title": "foxglove.ImageAnnotations",
  "description": "Array of annotations for a 2D image",
  "$comment": "Written by irbeacon after the Foxglove schema of the same name",
  "type": "object",
  "$defs": {
    "time": {
      "type": "object",
      "title": "time",
      "properties": {
        "sec": { "type": "integer", "minimum": 0 },
        "nsec": { "type": "integer", "minimum": 0, "maximum": 999999999 }
      }
    },
    "point2": {
      "type": "object",
      "title": "foxglove.Point2",
      "description": "A point representing a position in 2D space",
      "properties": {
        "x": { "type": "number", "description": "x coordinate position" },
        "y": { "type": "number", "description": "y coordinate position" }
      }
    },
    "color": {
      "type": "object",
      "title": "foxglove.Color",
      "description": "A color in RGBA format",
      "properties": {
        "r": { "type": "number", "description": "Red value between 0 and 1" },
        "g": { "type": "number", "description": "Green value between 0 and 1" },
        "b": { "type": "number", "description": "Blue value between 0 and 1" },
        "a": { "type": "number", "description": "Alpha value between 0 and 1" }
      }
    }
  },
  "properties": {
    "circles": {
      "type": "array",
      "description": "Circle annotations",
      "items": {
        "type": "object",
        "title": "foxglove.CircleAnnotation",
        "properties": {
          "timestamp": { "$ref": "#/$defs/time" },
          "position": { "$ref": "#/$defs/point2" },
          "diameter": { "type": "number", "description": "Circle diameter in pixels" },
          "thickness": { "type": "number", "description": "Line thickness in pixels" },
          "fill_color": { "$ref": "#/$defs/color" },
          "outline_color": { "$ref": "#/$defs/color" }
        }
      }
    },
    "points": {
      "type": "array",
      "description": "Points annotations",
      "items": {
        "type": "object",
        "title": "foxglove.PointsAnnotation",
        "properties": {
          "timestamp": { "$ref": "#/$defs/time" },
          "type": {
            "title": "foxglove.PointsAnnotationType",
            "description": "0 UNKNOWN, 1 POINTS, 2 LINE_LOOP, 3 LINE_STRIP, 4 LINE_LIST",
            "oneOf": [
              { "title": "UNKNOWN", "const": 0 },
              { "title": "POINTS", "const": 1 },
              { "title": "LINE_LOOP", "const": 2 },
              { "title": "LINE_STRIP", "const": 3 },
              { "title": "LINE_LIST", "const": 4 }
            ]
          },
          "points": { "type": "array", "items": { "$ref": "#/$defs/point2" } },
          "outline_color": { "$ref": "#/$defs/color" },
          "outline_colors": { "type": "array", "items": { "$ref": "#/$defs/color" } },
          "fill_color": { "$ref": "#/$defs/color" },
          "thickness": { "type": "number", "description": "Stroke thickness in pixels" }
        }
      }
    },
    "texts": {
      "type": "array",
      "description": "Text annotations",
      "items": {
        "type": "object",
        "title": "foxglove.TextAnnotation",
        "properties": {
          "timestamp": { "$ref": "#/$defs/time" },
          "position": { "$ref": "#/$defs/point2" },
          "text": { "type": "string" },
          "font_size": { "type": "number", "description": "Font size in pixels" },
          "text_color": { "$ref": "#/$defs/color" },
          "background_color": { "$ref": "#/$defs/color" }
        }
      }
    }
  }
}"##;

/// The schema name of the ground-truth channel.
pub const GROUND_TRUTH_SCHEMA_NAME: &str = "irbeacon.GroundTruth";

/// JSON schema of the ground-truth channel: one JSON object a frame; its fields belong to the
/// simulator, so the schema only fixes that it is an object.
pub const GROUND_TRUTH_JSONSCHEMA: &str = r#"{
  "title": "irbeacon.GroundTruth",
  "description": "Simulator ground truth for the image of the same log time (fields defined by beacon-sim)",
  "type": "object"
}"#;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_schemas_are_json_objects() {
        for s in [IMAGE_ANNOTATIONS_JSONSCHEMA, GROUND_TRUTH_JSONSCHEMA] {
            let v: serde_json::Value = serde_json::from_str(s).unwrap();
            assert_eq!(v["type"], "object");
        }
        let v: serde_json::Value = serde_json::from_str(IMAGE_ANNOTATIONS_JSONSCHEMA).unwrap();
        for key in ["circles", "points", "texts"] {
            assert_eq!(v["properties"][key]["type"], "array", "{key}");
        }
    }

    #[test]
    fn image_definition_has_its_dependencies() {
        let parts: Vec<&str> = IMAGE_MSG_DEF.split(&"=".repeat(80)).collect();
        assert_eq!(parts.len(), 3);
        assert!(parts[1].trim_start().starts_with("MSG: std_msgs/Header"));
        assert!(parts[2]
            .trim_start()
            .starts_with("MSG: builtin_interfaces/Time"));
    }
}
