//! Golden CDR bytes: produced by Python `rosbags` (an independent CDR implementation, ROS 2
//! Jazzy type store) for the same values, by `tests/interop/make_golden_cdr.py` (run it
//! from the repository root with the test venv). Our encoder must produce them byte for byte and our
//! decoder must read them back to equal values.

use metriscope_msgs::builtin_interfaces::Time;
use metriscope_msgs::rosgraph_msgs::Clock;
use metriscope_msgs::sensor_msgs::{Image, JointState};
use metriscope_msgs::{RosMessage, from_cdr, samples, to_cdr};

const TIME: &str = "00010000fdffffff00093d00";
const HEADER: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d6500";
const REGION_OF_INTEREST: &str = "000100000a000000140000001e0000002800000000";
const POINT_FIELD: &str = "00010000090000006e6f726d616c5f78000000000c0000000800000003000000";
const POINT: &str = "00010000000000000000f83f00000000000002c095d626e80b2e113e";
const VECTOR3: &str = "000100000000000000000080ffffffffffffef7f0000000000001000";
const QUATERNION: &str = "00010000000000000000e03f000000000000e0bf000000000000e03f000000000000e0bf";
const POSE: &str = "00010000000000000000f83f00000000000002c095d626e80b2e113e000000000000e03f000000000000e0bf000000000000e03f000000000000e0bf";
const TRANSFORM: &str = "000100000000000000000080ffffffffffffef7f0000000000001000000000000000e03f000000000000e0bf000000000000e03f000000000000e0bf";
const STRING: &str = "000100001100000068656c6c6f206d6574726973636f706500";
const IMAGE: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d650000000002000000030000000500000072676238000000000900000012000000000102030405060708090a0b0c0d0e0f1011";
const CAMERA_INFO: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d650000000000010000400100000a000000706c756d625f626f62000000050000009a9999999999b93f9a9999999999c9bffca9f1d24d62503ffca9f1d24d62603f00000000000000000000000000c072400000000000000000000000000000644000000000000000000000000000d07240000000000000604000000000000000000000000000000000000000000000f03f000000000000f03f000000000000000000000000000000000000000000000000000000000000f03f000000000000000000000000000000000000000000000000000000000000f03f0000000000c0724000000000000000000000000000006440000000000000000000000000000000000000000000d072400000000000006040000000000000000000000000000000000000000000000000000000000000f03f000000000000000000000000000000000100000002000000030000000400000001";
const JOINT_STATE: &str = "00010000050000000600000001000000000000000400000004000000796177000600000070697463680000000a000000696e73657274696f6e00000005000000726f6c6c00000000040000009a9999999999b93f9a9999999999c9bf9a9999999999a93f333333333333d33f0000000000000000";
const POINT_CLOUD2: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d650000000001000000010000000200000002000000780000000000000007000000010000000400000072676200040000000700000001000000000000000800000008000000080000000000803f010203ff01";
const POSE_STAMPED: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d6500000000000000007b14ae47e17a843f7b14ae47e17a94bfb81e85eb51b89e3f00000000000000000000000000000000cd3b7f669ea0e63fcd3b7f669ea0e63f";
const TRANSFORM_STAMPED: &str = "0001000007000000080000000a000000626173655f6c696e6b000000090000007961775f6c696e6b00000000000000000000f03f00000000000000400000000000000840000000000000000000000000000000000000000000000000000000000000f03f";
const TF_MESSAGE: &str = "000100000100000007000000080000000a000000626173655f6c696e6b000000090000007961775f6c696e6b0000000000000000000000000000f03f00000000000000400000000000000840000000000000000000000000000000000000000000000000000000000000f03f";
const CLOCK: &str = "000100002a000000ffc99a3b";
const SCALE_ESTIMATE: &str = "0001000000f1536515cd5b071500000063616d6572615f6f70746963616c5f6672616d650000000000000000000000000000e03f000000000000d03f0f00000000000000000000000000e83f01";

fn check<T: RosMessage>(msg: T, golden_hex: &str) {
    let golden = hex::decode(golden_hex).expect("golden hex");
    let ours = to_cdr(&msg).expect("encode");
    assert_eq!(
        hex::encode(&ours),
        golden_hex,
        "{} encoding differs",
        T::type_name()
    );
    let back: T = from_cdr(&golden).expect("decode golden");
    assert_eq!(back, msg, "{} decoding differs", T::type_name());
}

#[test]
fn time() {
    check(samples::time(), TIME);
}

#[test]
fn header() {
    check(samples::header(), HEADER);
}

#[test]
fn region_of_interest() {
    check(samples::region_of_interest(), REGION_OF_INTEREST);
}

#[test]
fn point_field() {
    check(samples::point_field(), POINT_FIELD);
}

#[test]
fn point() {
    check(samples::point(), POINT);
}

#[test]
fn vector3() {
    check(samples::vector3(), VECTOR3);
}

#[test]
fn quaternion() {
    check(samples::quaternion(), QUATERNION);
}

#[test]
fn pose() {
    check(samples::pose(), POSE);
}

#[test]
fn transform() {
    check(samples::transform(), TRANSFORM);
}

#[test]
fn string() {
    check(samples::string(), STRING);
}

#[test]
fn image() {
    check(samples::image(), IMAGE);
}

#[test]
fn camera_info() {
    check(samples::camera_info(), CAMERA_INFO);
}

#[test]
fn joint_state() {
    check(samples::joint_state(), JOINT_STATE);
}

#[test]
fn point_cloud2() {
    check(samples::point_cloud2(), POINT_CLOUD2);
}

#[test]
fn pose_stamped() {
    check(samples::pose_stamped(), POSE_STAMPED);
}

#[test]
fn transform_stamped() {
    check(samples::transform_stamped(), TRANSFORM_STAMPED);
}

#[test]
fn tf_message() {
    check(samples::tf_message(), TF_MESSAGE);
}

#[test]
fn clock() {
    check(samples::clock(), CLOCK);
}

#[test]
fn scale_estimate() {
    check(samples::scale_estimate(), SCALE_ESTIMATE);
}

#[test]
fn big_endian_payload_decodes() {
    // Clock as CDR_BE: header 00 00 00 00, then sec and nanosec big endian.
    let bytes = hex::decode("000000000000002a3b9ac9ff").expect("hex");
    let clock: Clock = from_cdr(&bytes).expect("decode BE");
    assert_eq!(
        clock.clock,
        Time {
            sec: 42,
            nanosec: 999_999_999
        }
    );
}

#[test]
fn truncated_and_foreign_payloads_are_errors_not_panics() {
    let golden = hex::decode(IMAGE).expect("hex");
    for cut in 0..golden.len() {
        assert!(
            from_cdr::<Image>(&golden[..cut]).is_err(),
            "cut at {cut} decoded"
        );
    }
    // XCDR2 (encapsulation 0x0007) is refused with a message naming the type.
    let mut xcdr2 = golden.clone();
    xcdr2[1] = 0x07;
    let err = from_cdr::<Image>(&xcdr2).expect_err("XCDR2 accepted");
    assert!(err.to_string().contains("sensor_msgs/msg/Image"), "{err}");
    // A sequence length (the joint-name count) far beyond the buffer must not allocate or
    // panic.
    let mut huge = hex::decode(JOINT_STATE).expect("hex");
    huge[20..24].copy_from_slice(&u32::MAX.to_le_bytes());
    assert!(from_cdr::<JointState>(&huge).is_err());
}

#[test]
fn samples_cover_every_known_type() {
    let mut sampled: Vec<String> = samples::all().into_iter().map(|s| s.type_name).collect();
    sampled.sort();
    let mut known = metriscope_msgs::known_type_names();
    known.sort();
    assert_eq!(sampled, known);
}
