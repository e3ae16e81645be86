//! Helpers shared by the SLCAN test binaries.

use hal::CanFrame;

/// Deterministic frames covering ID 0x000 and 0x7FF and every DLC 0..=8.
pub fn test_frames(n: usize) -> Vec<CanFrame> {
    let mut frames = vec![
        CanFrame::new(0x000, &[0x00; 8]).expect("valid"),
        CanFrame::new(0x7FF, &[0xFF; 8]).expect("valid"),
    ];
    frames.extend((0..n.saturating_sub(2)).map(|i| {
        let id = ((i * 0x2B9) % 0x800) as u16;
        let data: Vec<u8> = (0..i % 9).map(|k| (i * 31 + k * 17) as u8).collect();
        CanFrame::new(id, &data).expect("valid")
    }));
    frames.truncate(n);
    frames
}
