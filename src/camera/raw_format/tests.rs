use super::*;
use crate::camera::decode::unpack_raw;
use crate::sensor::mosaic::demosaic;

/// The 12-bit codes of `tests/fixtures/raw/` (8 × 2), written out by hand.
const CODES_12: [[u16; 8]; 2] = [
    [0x000, 0xFFF, 0xA5A, 0x5A5, 0x001, 0x800, 0x123, 0xFED],
    [0xFFE, 0x003, 0x800, 0x7FF, 0x100, 0xABC, 0x0F0, 0xF0F],
];
/// The 10-bit codes of `SRGGB10_CSI2P.bin`.
const CODES_10: [[u16; 8]; 2] = [
    [0x000, 0x3FF, 0x2A5, 0x15A, 0x001, 0x200, 0x123, 0x3ED],
    [0x3FE, 0x003, 0x200, 0x1FF, 0x100, 0x2BC, 0x0F0, 0x30F],
];

fn fixture(name: &str) -> Vec<u8> {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/raw").join(name);
    std::fs::read(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn flat(codes: &[[u16; 8]; 2], shift: u32) -> Vec<u16> {
    codes.iter().flatten().map(|&c| c << shift).collect()
}

#[test]
fn names_classify_by_pattern_depth_and_packing() {
    let bayer = |cfa, bits, packing| FormatKind::Bayer(RawFormat { cfa, bits, packing });
    assert_eq!(classify("SRGGB12_CSI2P"), bayer(Cfa::Rggb, 12, RawPacking::Csi2P12));
    assert_eq!(classify("SBGGR10_CSI2P"), bayer(Cfa::Bggr, 10, RawPacking::Csi2P10));
    assert_eq!(classify("SGRBG12"), bayer(Cfa::Grbg, 12, RawPacking::Sixteen));
    assert_eq!(classify("SGBRG16"), bayer(Cfa::Gbrg, 16, RawPacking::Sixteen));
    assert_eq!(classify("SRGGB8"), bayer(Cfa::Rggb, 8, RawPacking::Eight));
    for compressed in ["RGGB_PISP_COMP1", "BGGR_PISP_COMP1", "GBRG_PISP_COMP2", "MONO_PISP_COMP1"] {
        assert_eq!(classify(compressed), FormatKind::Compressed, "{compressed}");
    }
    for unreadable in ["SBGGR10_IPU3", "SRGGB14_CSI2P", "SRGGB8_CSI2P"] {
        assert_eq!(classify(unreadable), FormatKind::UnreadableBayer, "{unreadable}");
    }
    for other in ["YUYV", "BGR888", "MJPEG", "NV12", "S", "SXXXX12", "SRGGB", ""] {
        assert_eq!(classify(other), FormatKind::NotBayer, "{other}");
    }
}

#[test]
fn the_request_is_the_unpacked_form_of_the_default() {
    let listed = |names: &[&str]| names.iter().map(|s| s.to_string()).collect::<Vec<_>>();
    // A Pi 4's unicam lists both forms of the sensor's mode.
    assert_eq!(
        unpacked_request("SRGGB12_CSI2P", &listed(&["SRGGB10_CSI2P", "SRGGB12_CSI2P", "SRGGB12"])).as_deref(),
        Some("SRGGB12")
    );
    // A pipeline that lists nothing is asked for the unpacked form anyway.
    assert_eq!(unpacked_request("SBGGR10_CSI2P", &[]).as_deref(), Some("SBGGR10"));
    // A Pi 5's front end lists 16-bit containers and its compression.
    assert_eq!(unpacked_request("SRGGB12_CSI2P", &listed(&["SRGGB16", "RGGB_PISP_COMP1"])).as_deref(), Some("SRGGB16"));
    assert_eq!(unpacked_request("BGGR_PISP_COMP1", &listed(&["BGGR_PISP_COMP1"])).as_deref(), Some("SBGGR16"));
    // A packed-only pipeline keeps its lossless default.
    assert_eq!(unpacked_request("SRGGB10_CSI2P", &listed(&["SRGGB10_CSI2P"])).as_deref(), Some("SRGGB10_CSI2P"));
    assert_eq!(unpacked_request("YUYV", &[]), None);
}

#[test]
fn a_compressed_grant_is_refused_naming_both_formats() {
    let err = check_granted("SRGGB12", "RGGB_PISP_COMP1").unwrap_err();
    assert_eq!(err, RawFormatError::Compressed { granted: "RGGB_PISP_COMP1".into(), asked: "SRGGB12".into() });
    let text = err.to_string();
    assert!(text.contains("RGGB_PISP_COMP1") && text.contains("SRGGB12") && text.contains("lossy"), "{text}");
    assert!(matches!(check_granted("SRGGB10", "SRGGB10_IPU3"), Err(RawFormatError::Unreadable { .. })));
    assert_eq!(
        check_granted("SRGGB12", "SBGGR16"),
        Ok(Some(RawFormat { cfa: Cfa::Bggr, bits: 16, packing: RawPacking::Sixteen }))
    );
    assert_eq!(check_granted("SRGGB12", "BGR888"), Ok(None));
}

/// Each recorded layout decodes to the codes written out above, skipping the row padding.
#[test]
fn recorded_frames_of_each_layout_decode_to_their_codes() {
    for (name, want) in [
        ("SRGGB10_CSI2P", flat(&CODES_10, 0)),
        ("SRGGB12_CSI2P", flat(&CODES_12, 0)),
        ("SRGGB12", flat(&CODES_12, 0)),
        ("SBGGR16", flat(&CODES_12, 4)),
    ] {
        let FormatKind::Bayer(format) = classify(name) else { panic!("{name} is not Bayer") };
        let bytes = fixture(&format!("{name}.bin"));
        let got = unpack_raw(&bytes, 8, 2, 32, format.packing).unwrap_or_else(|| panic!("{name}: too short"));
        assert_eq!(got, want, "{name}");
        // One byte short of the last row's samples is refused, not read past.
        let row_bytes = match format.packing {
            RawPacking::Csi2P10 => 10,
            RawPacking::Csi2P12 => 12,
            _ => 16,
        };
        assert!(unpack_raw(&bytes[..32 + row_bytes - 1], 8, 2, 32, format.packing).is_none(), "{name}");
    }
}

/// The same light reads the same whatever container the pipeline granted: a 12-bit sample in
/// its own word (a Pi 4) and at the top of 16 bits (a Pi 5) demosaic to the same image.
#[test]
fn a_sixteen_bit_container_relights_like_the_sensors_own_depth() {
    let sensor = SensorProfile {
        name: "imx477".into(),
        bits: 12,
        black_level: 256.0,
        white_level: 4095.0,
        cfa: Cfa::Bggr,
        colour_matrix: None,
    };
    let twelve = RawFormat { cfa: Cfa::Rggb, bits: 12, packing: RawPacking::Sixteen };
    let sixteen = RawFormat { cfa: Cfa::Rggb, bits: 16, packing: RawPacking::Sixteen };
    let p16 = sixteen.profile(&sensor);
    assert_eq!((p16.black_level, p16.white_level, p16.bits, p16.cfa), (4096.0, 65520.0, 16, Cfa::Rggb));
    let a = demosaic(&flat(&CODES_12, 0), 8, 2, &twelve.profile(&sensor), [1.5, 1.2]);
    let b = demosaic(&flat(&CODES_12, 4), 8, 2, &p16, [1.5, 1.2]);
    assert_eq!(a.data, b.data);
    assert!(a.data.iter().any(|&v| v > 0.3), "the frame is not all dark");
}
