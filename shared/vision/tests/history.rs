//! The contiguous ring history against a naive VecDeque model.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use russ_vision::{HistoryError, HistoryParams, HistoryRing};
use std::collections::VecDeque;

/// The obvious model: a deque of the last T frames, zero frames for gaps.
struct Model {
    frames: VecDeque<Vec<f32>>,
    capacity: usize,
    newest: Option<u64>,
}

impl Model {
    fn push(&mut self, seq: u64, frame: &[f32]) -> bool {
        if let Some(n) = self.newest {
            if seq <= n {
                return false;
            }
            for _ in n + 1..seq {
                self.append(vec![0.0; frame.len()]);
            }
        }
        self.newest = Some(seq);
        self.append(frame.to_vec());
        true
    }

    fn append(&mut self, frame: Vec<f32>) {
        self.frames.push_back(frame);
        if self.frames.len() > self.capacity {
            self.frames.pop_front();
        }
    }

    fn window(&self, frame_len: usize) -> Vec<f32> {
        let padding = self.capacity - self.frames.len();
        let mut out = vec![0.0; padding * frame_len];
        for f in &self.frames {
            out.extend_from_slice(f);
        }
        out
    }
}

fn frame_of(value: f32, len: usize) -> Vec<f32> {
    (0..len).map(|i| value + i as f32 * 1e-3).collect()
}

#[test]
fn window_is_contiguous_in_order_and_survives_wrap_around() {
    let mut ring = HistoryRing::new(&HistoryParams { frames: 4 }, 2, 3).unwrap();
    assert!(ring.window().iter().all(|&v| v == 0.0));
    for seq in 0..10u64 {
        ring.push(seq, &frame_of(seq as f32 + 1.0, 6)).unwrap();
        let window = ring.window();
        assert_eq!(window.len(), 4 * 6);
        for slot in 0..4 {
            let age = 3 - slot as i64;
            let expected_seq = seq as i64 - age;
            let expected = if expected_seq < 0 {
                0.0
            } else {
                expected_seq as f32 + 1.0
            };
            assert_eq!(window[slot * 6], expected, "seq {seq} slot {slot}");
        }
        assert_eq!(ring.newest(), &frame_of(seq as f32 + 1.0, 6)[..]);
        assert_eq!(ring.fill_level(), (seq as usize + 1).min(4));
    }
}

#[test]
fn duplicates_and_reordering_are_rejected_and_gaps_filled() {
    let mut ring = HistoryRing::new(&HistoryParams { frames: 5 }, 1, 2).unwrap();
    ring.push(10, &[1.0, 1.0]).unwrap();
    assert_eq!(
        ring.push(10, &[2.0, 2.0]),
        Err(HistoryError::Duplicate { seq: 10 })
    );
    assert_eq!(
        ring.push(9, &[2.0, 2.0]),
        Err(HistoryError::OutOfOrder { seq: 9, newest: 10 })
    );
    assert!(matches!(
        ring.push(11, &[1.0]),
        Err(HistoryError::WrongFrameLength {
            expected: 2,
            got: 1
        })
    ));
    assert_eq!(ring.push(13, &[3.0, 3.0]).unwrap().gap_frames, 2);
    assert_eq!(
        ring.window(),
        &[0.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.0, 3.0, 3.0]
    );
    assert_eq!(ring.push(100, &[4.0, 4.0]).unwrap().gap_frames, 5);
    assert_eq!(
        ring.window(),
        &[0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 4.0, 4.0]
    );
    ring.push_zero(101).unwrap();
    assert_eq!(ring.newest(), &[0.0, 0.0]);
    let c = ring.counters();
    assert_eq!(
        (c.accepted, c.duplicates, c.out_of_order, c.wrong_length),
        (4, 1, 1, 1)
    );
    assert_eq!((c.gap_frames_inserted, c.resets), (2, 1));
    assert_eq!(ring.newest_seq(), Some(101));
}

#[test]
fn matches_a_vecdeque_model_on_random_sequences() {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for case in 0..50 {
        let capacity = rng.random_range(1..12);
        let (h, w) = (rng.random_range(1..4), rng.random_range(1..4));
        let len = h * w;
        let mut ring = HistoryRing::new(&HistoryParams { frames: capacity }, h, w).unwrap();
        let mut model = Model {
            frames: VecDeque::new(),
            capacity,
            newest: None,
        };
        let mut seq: u64 = rng.random_range(0..1000);
        for step in 0..200 {
            // Mostly the next frame; sometimes a duplicate, an old one or a gap.
            let candidate = match rng.random_range(0..10) {
                0 => seq,
                1 => seq.saturating_sub(rng.random_range(1..5)),
                2 => seq + rng.random_range(2..(2 * capacity as u64 + 3)),
                _ => seq + 1,
            };
            let frame = frame_of(rng.random_range(1.0..100.0), len);
            let accepted = model.push(candidate, &frame);
            assert_eq!(
                ring.push(candidate, &frame).is_ok(),
                accepted,
                "case {case} step {step}"
            );
            if accepted {
                seq = candidate;
            }
            assert_eq!(
                ring.window(),
                &model.window(len)[..],
                "case {case} step {step}"
            );
        }
    }
}

#[test]
fn clear_starts_a_new_time_axis_and_keeps_the_counters() {
    let mut ring = HistoryRing::new(&HistoryParams { frames: 4 }, 1, 2).unwrap();
    for seq in 10..16u64 {
        ring.push(seq, &frame_of(seq as f32, 2)).unwrap();
    }
    assert!(ring.push(3, &frame_of(3.0, 2)).is_err());
    ring.clear();
    assert_eq!(ring.fill_level(), 0);
    assert_eq!(ring.newest_seq(), None);
    assert!(ring.window().iter().all(|&v| v == 0.0));
    // Sequence numbers that started again are accepted on the new axis.
    ring.push(3, &frame_of(3.0, 2)).unwrap();
    ring.push(4, &frame_of(4.0, 2)).unwrap();
    assert_eq!(ring.fill_level(), 2);
    let window = ring.window();
    assert_eq!(&window[..4], &[0.0; 4]);
    assert_eq!(window[4], 3.0);
    assert_eq!(window[6], 4.0);
    assert_eq!(ring.counters().accepted, 8);
    assert_eq!(ring.counters().out_of_order, 1);
}
