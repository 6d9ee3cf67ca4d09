//! BVH motion files: the `HIERARCHY` (joints, `OFFSET`s in file units,
//! `CHANNELS`) and the `MOTION` (one line of channel values per frame;
//! positions in file units, rotations in degrees).
//!
//! A joint's local rotation is the product of its rotation channels in the
//! order they are listed: `CHANNELS 3 Zrotation Xrotation Yrotation` with
//! values (z, x, y) is `R = Rz(z)·Rx(x)·Ry(y)` (matrices on column vectors),
//! the convention of Biovision, Motionbuilder, Blender and mixamo. A joint's
//! position is `parent position + parent rotation · (OFFSET + position
//! channels)`. With every channel zero the skeleton is in its rest pose.
//! Units are whatever the file uses (centimetres for mixamo, inches-ish for
//! the CMU conversions); [`crate::retarget`] scales them to metres.

use std::path::Path;

use glam::{Mat3, Vec3};

use crate::error::DataError;
use crate::input::limits::{
    MAX_BVH_DEPTH, MAX_BVH_FRAMES, MAX_BVH_JOINTS, MAX_BVH_VALUES, MAX_FRAME_SECONDS,
    MIN_FRAME_SECONDS, frame_seconds_ok,
};

/// One channel of a joint.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Channel {
    /// Translation along x (file units).
    Xposition,
    /// Translation along y (file units).
    Yposition,
    /// Translation along z (file units).
    Zposition,
    /// Rotation about x (degrees).
    Xrotation,
    /// Rotation about y (degrees).
    Yrotation,
    /// Rotation about z (degrees).
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Self> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Self::Xposition,
            "yposition" => Self::Yposition,
            "zposition" => Self::Zposition,
            "xrotation" => Self::Xrotation,
            "yrotation" => Self::Yrotation,
            "zrotation" => Self::Zrotation,
            _ => return None,
        })
    }
}

/// One joint of the hierarchy (parents precede children).
#[derive(Debug, Clone, PartialEq)]
pub struct BvhJoint {
    /// The joint's name as written after `ROOT`/`JOINT`.
    pub name: String,
    /// Index of the parent joint (`None` for the root).
    pub parent: Option<usize>,
    /// Rest offset from the parent joint, parent frame, file units.
    pub offset: Vec3,
    /// The joint's channels in file order (the order its values are applied).
    pub channels: Vec<Channel>,
    /// Index of this joint's first value in a frame's value row.
    pub first_value: usize,
    /// Offset of the `End Site`, when the joint has one (file units).
    pub end_site: Option<Vec3>,
}

/// A parsed BVH file.
#[derive(Debug, Clone, PartialEq)]
pub struct Bvh {
    /// The hierarchy in file order (parents first).
    pub joints: Vec<BvhJoint>,
    /// Seconds per frame (`Frame Time`), in [`MIN_FRAME_SECONDS`,
    /// `MAX_FRAME_SECONDS`].
    pub frame_seconds: f32,
    /// One row of channel values per frame (file units, degrees).
    pub frames: Vec<Vec<f32>>,
}

/// Tokens with their 1-based line numbers.
struct Tokens<'a> {
    items: Vec<(&'a str, usize)>,
    next: usize,
    path: &'a Path,
}

impl<'a> Tokens<'a> {
    fn err(&self, line: usize, m: impl std::fmt::Display) -> DataError {
        DataError::malformed(self.path, "bvh", format!("line {line}: {m}"))
    }

    fn take(&mut self, what: &str) -> Result<(&'a str, usize), DataError> {
        let t = self.items.get(self.next).copied().ok_or_else(|| {
            DataError::malformed(
                self.path,
                "bvh",
                format!("file ends where {what} was expected (truncated?)"),
            )
        })?;
        self.next += 1;
        Ok(t)
    }

    fn expect(&mut self, word: &str) -> Result<usize, DataError> {
        let (t, line) = self.take(&format!("'{word}'"))?;
        if t.eq_ignore_ascii_case(word) {
            Ok(line)
        } else {
            Err(self.err(line, format!("expected '{word}', found '{t}'")))
        }
    }

    fn number(&mut self, what: &str) -> Result<f32, DataError> {
        let (t, line) = self.take(what)?;
        let v: f32 = t
            .parse()
            .map_err(|_| self.err(line, format!("{what}: '{t}' is not a number")))?;
        if !v.is_finite() {
            return Err(self.err(line, format!("{what} is not finite ('{t}')")));
        }
        Ok(v)
    }

    fn vec3(&mut self, what: &str) -> Result<Vec3, DataError> {
        Ok(Vec3::new(
            self.number(what)?,
            self.number(what)?,
            self.number(what)?,
        ))
    }
}

/// Parses the text of a BVH file (`path` names it in errors).
pub fn parse_bvh(text: &str, path: &Path) -> Result<Bvh, DataError> {
    let motion_at = find_motion(text);
    let (hier_text, motion_text) = match motion_at {
        Some(i) => (&text[..i], Some(&text[i..])),
        None => (text, None),
    };
    let mut t = Tokens {
        items: hier_text
            .lines()
            .enumerate()
            .flat_map(|(i, l)| l.split_whitespace().map(move |w| (w, i + 1)))
            .collect(),
        next: 0,
        path,
    };
    t.expect("HIERARCHY")?;
    let (root, line) = t.take("'ROOT'")?;
    if !root.eq_ignore_ascii_case("ROOT") {
        return Err(t.err(line, format!("expected 'ROOT', found '{root}'")));
    }
    let mut joints = Vec::new();
    let mut values = 0usize;
    parse_joint(&mut t, None, 1, &mut joints, &mut values)?;
    if let Some(&(w, line)) = t.items.get(t.next) {
        return Err(t.err(
            line,
            format!("unexpected '{w}' after the root joint (one root only; 'MOTION' expected)"),
        ));
    }
    let motion_text = motion_text.ok_or_else(|| {
        DataError::malformed(path, "bvh", "no MOTION section (truncated?)".to_string())
    })?;
    let first_line = text[..motion_at.unwrap_or(0)].lines().count() + 1;
    let (frame_seconds, frames) = parse_motion(motion_text, first_line, values, path)?;
    Ok(Bvh {
        joints,
        frame_seconds,
        frames,
    })
}

/// Byte offset of the `MOTION` keyword at the start of a line.
fn find_motion(text: &str) -> Option<usize> {
    let mut offset = 0;
    for l in text.split_inclusive('\n') {
        if l.trim_start().to_ascii_uppercase().starts_with("MOTION") {
            return Some(offset + (l.len() - l.trim_start().len()));
        }
        offset += l.len();
    }
    None
}

fn parse_joint(
    t: &mut Tokens<'_>,
    parent: Option<usize>,
    depth: usize,
    joints: &mut Vec<BvhJoint>,
    values: &mut usize,
) -> Result<(), DataError> {
    let (name, line) = t.take("a joint name")?;
    if depth > MAX_BVH_DEPTH {
        return Err(t.err(
            line,
            format!(
                "joint '{name}' is nested {depth} deep, more than the limit of {MAX_BVH_DEPTH} \
                 (see docs/limits.md)"
            ),
        ));
    }
    if joints.len() >= MAX_BVH_JOINTS {
        return Err(t.err(
            line,
            format!(
                "joint '{name}' is one more than the limit of {MAX_BVH_JOINTS} joints \
                 (see docs/limits.md)"
            ),
        ));
    }
    if name == "{" {
        return Err(t.err(line, "joint has no name"));
    }
    if joints.iter().any(|j: &BvhJoint| j.name == name) {
        return Err(t.err(line, format!("joint '{name}' appears twice")));
    }
    t.expect("{")?;
    t.expect("OFFSET")?;
    let offset = t.vec3(&format!("OFFSET of '{name}'"))?;
    let mut channels = Vec::new();
    let (w, line) = t.take("'CHANNELS'")?;
    if !w.eq_ignore_ascii_case("CHANNELS") {
        return Err(t.err(
            line,
            format!("joint '{name}': expected 'CHANNELS', found '{w}'"),
        ));
    }
    let (count, line) = t.take("a channel count")?;
    let count: usize = count.parse().map_err(|_| {
        t.err(
            line,
            format!("joint '{name}': channel count '{count}' is not a whole number"),
        )
    })?;
    if count > 6 {
        return Err(t.err(
            line,
            format!("joint '{name}' declares {count} channels (at most 6)"),
        ));
    }
    for k in 0..count {
        let (c, cline) = t.take("a channel name")?;
        let ch = Channel::parse(c).ok_or_else(|| {
            t.err(
                cline,
                format!(
                    "joint '{name}' declares {count} channels but channel {} is '{c}', \
                     not one of X/Y/Z position/rotation",
                    k + 1
                ),
            )
        })?;
        if channels.contains(&ch) {
            return Err(t.err(cline, format!("joint '{name}' repeats channel '{c}'")));
        }
        channels.push(ch);
    }
    let index = joints.len();
    joints.push(BvhJoint {
        name: name.to_string(),
        parent,
        offset,
        channels,
        first_value: *values,
        end_site: None,
    });
    *values += count;
    loop {
        let (w, line) = t.take("'JOINT', 'End Site' or '}'")?;
        match w.to_ascii_uppercase().as_str() {
            "}" => return Ok(()),
            "JOINT" => parse_joint(t, Some(index), depth + 1, joints, values)?,
            "END" => {
                t.expect("Site")?;
                t.expect("{")?;
                t.expect("OFFSET")?;
                let v = t.vec3(&format!("End Site OFFSET of '{name}'"))?;
                joints[index].end_site = Some(v);
                t.expect("}")?;
            }
            "CHANNELS" => {
                return Err(t.err(
                    line,
                    format!("joint '{name}' has a second CHANNELS line (wrong channel count?)"),
                ));
            }
            _ => {
                return Err(t.err(
                    line,
                    format!(
                        "joint '{name}': expected 'JOINT', 'End Site' or '}}', found '{w}' \
                         (wrong channel count?)"
                    ),
                ));
            }
        }
    }
}

fn parse_motion(
    text: &str,
    first_line: usize,
    values: usize,
    path: &Path,
) -> Result<(f32, Vec<Vec<f32>>), DataError> {
    let err =
        |line: usize, m: String| DataError::malformed(path, "bvh", format!("line {line}: {m}"));
    let mut lines = text
        .lines()
        .enumerate()
        .map(|(i, l)| (i + first_line, l.trim()))
        .filter(|(_, l)| !l.is_empty());
    let mut header = |key: &str| -> Result<(usize, String), DataError> {
        let (line, l) = lines.next().ok_or_else(|| {
            DataError::malformed(
                path,
                "bvh",
                format!("file ends before '{key}' (truncated?)"),
            )
        })?;
        let rest = l
            .get(..key.len())
            .filter(|h| h.eq_ignore_ascii_case(key))
            .map(|_| l[key.len()..].trim().to_string())
            .ok_or_else(|| err(line, format!("expected '{key}', found '{l}'")))?;
        Ok((line, rest))
    };
    let (mline, rest) = header("MOTION")?;
    if !rest.is_empty() {
        return Err(err(mline, format!("unexpected '{rest}' after MOTION")));
    }
    let (fline, count) = header("Frames:")?;
    let count: usize = count.parse().map_err(|_| {
        err(
            fline,
            format!("frame count '{count}' is not a whole number"),
        )
    })?;
    if count > MAX_BVH_FRAMES {
        return Err(err(
            fline,
            format!(
                "'Frames: {count}' is more than the limit of {MAX_BVH_FRAMES} frames \
                 (see docs/limits.md)"
            ),
        ));
    }
    if count.saturating_mul(values) > MAX_BVH_VALUES {
        return Err(err(
            fline,
            format!(
                "'Frames: {count}' × {values} channels is more than the limit of \
                 {MAX_BVH_VALUES} values (see docs/limits.md)"
            ),
        ));
    }
    let (tline, dt) = header("Frame Time:")?;
    let dt: f32 = dt
        .parse()
        .map_err(|_| err(tline, format!("frame time '{dt}' is not a number")))?;
    if !frame_seconds_ok(dt) {
        return Err(err(
            tline,
            format!("frame time {dt} s must be in [{MIN_FRAME_SECONDS}, {MAX_FRAME_SECONDS}] s"),
        ));
    }
    // Never trust the count for preallocation beyond the lines present.
    let mut frames = Vec::with_capacity(count.min(text.len() / 2 + 1));
    for (line, l) in lines {
        let f = frames.len();
        if f == count {
            return Err(err(
                line,
                format!("more frame lines than the {count} declared by 'Frames:'"),
            ));
        }
        let row = l
            .split_whitespace()
            .map(|w| {
                w.parse::<f32>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| err(line, format!("frame {f}: '{w}' is not a finite number")))
            })
            .collect::<Result<Vec<f32>, _>>()?;
        if row.len() != values {
            return Err(err(
                line,
                format!(
                    "frame {f} has {} values, the hierarchy declares {values} channels",
                    row.len()
                ),
            ));
        }
        frames.push(row);
    }
    if frames.len() != count {
        return Err(DataError::malformed(
            path,
            "bvh",
            format!(
                "'Frames: {count}' but only {} frame lines (truncated?)",
                frames.len()
            ),
        ));
    }
    if count == 0 {
        return Err(err(fline, "no frames".into()));
    }
    Ok((dt, frames))
}

/// Reads and parses a BVH file.
pub fn read_bvh(path: &Path) -> Result<Bvh, DataError> {
    let text = crate::input::read_text(
        path,
        crate::input::limits::MAX_MOTION_FILE_BYTES,
        "BVH file",
    )?;
    parse_bvh(&text, path)
}

/// Rotation about a coordinate axis by `deg` degrees.
fn axis_rotation(ch: Channel, deg: f32) -> Mat3 {
    let a = deg.to_radians();
    match ch {
        Channel::Xrotation => Mat3::from_rotation_x(a),
        Channel::Yrotation => Mat3::from_rotation_y(a),
        Channel::Zrotation => Mat3::from_rotation_z(a),
        _ => Mat3::IDENTITY,
    }
}

impl Bvh {
    /// Index of the joint named `name`, if any.
    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Local rotation of `joint` in `frame` (parent frame).
    pub fn local_rotation(&self, frame: usize, joint: usize) -> Mat3 {
        let j = &self.joints[joint];
        let row = &self.frames[frame][j.first_value..j.first_value + j.channels.len()];
        j.channels
            .iter()
            .zip(row)
            .fold(Mat3::IDENTITY, |r, (&c, &v)| r * axis_rotation(c, v))
    }

    /// Local translation of `joint` in `frame`: OFFSET + position channels
    /// (file units, parent frame).
    pub fn local_translation(&self, frame: usize, joint: usize) -> Vec3 {
        let j = &self.joints[joint];
        let row = &self.frames[frame][j.first_value..j.first_value + j.channels.len()];
        let mut t = j.offset;
        for (&c, &v) in j.channels.iter().zip(row) {
            match c {
                Channel::Xposition => t.x += v,
                Channel::Yposition => t.y += v,
                Channel::Zposition => t.z += v,
                _ => {}
            }
        }
        t
    }

    /// Global rotations and positions (file units) of every joint in `frame`.
    pub fn global(&self, frame: usize) -> (Vec<Mat3>, Vec<Vec3>) {
        let mut rot = Vec::with_capacity(self.joints.len());
        let mut pos = Vec::with_capacity(self.joints.len());
        for (k, j) in self.joints.iter().enumerate() {
            let local = self.local_rotation(frame, k);
            let t = self.local_translation(frame, k);
            match j.parent {
                None => {
                    rot.push(local);
                    pos.push(t);
                }
                Some(p) => {
                    pos.push(pos[p] + rot[p] * t);
                    rot.push(rot[p] * local);
                }
            }
        }
        (rot, pos)
    }

    /// Rest positions (every channel zero: offsets summed), file units.
    pub fn rest_positions(&self) -> Vec<Vec3> {
        let mut pos: Vec<Vec3> = Vec::with_capacity(self.joints.len());
        for j in &self.joints {
            let p = j.parent.map_or(Vec3::ZERO, |p| pos[p]);
            pos.push(p + j.offset);
        }
        pos
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TINY: &str = "HIERARCHY
ROOT Hips
{
  OFFSET 0 90 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT Chest
  {
    OFFSET 0 20 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    End Site
    {
      OFFSET 0 30 0
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
0 0 0 0 0 0 0 0 0
1 2 3 90 0 0 10 20 30
";

    #[test]
    fn parses_and_composes_in_channel_order() {
        let p = Path::new("tiny.bvh");
        let b = parse_bvh(TINY, p).unwrap();
        assert_eq!(b.joints.len(), 2);
        assert_eq!(b.joints[1].first_value, 6);
        assert_eq!(b.joints[1].end_site, Some(Vec3::new(0.0, 30.0, 0.0)));
        assert_eq!(b.frames.len(), 2);
        assert!((b.frame_seconds - 0.04).abs() < 1e-7);
        let r = b.local_rotation(1, 1);
        let want = Mat3::from_rotation_x(10f32.to_radians())
            * Mat3::from_rotation_y(20f32.to_radians())
            * Mat3::from_rotation_z(30f32.to_radians());
        assert!(r.abs_diff_eq(want, 1e-6));
        // Root: translation 90 + (1,2,3); Zrotation 90 turns the chest
        // offset (0, 20, 0) to (−20, 0, 0).
        let (_, pos) = b.global(1);
        assert!((pos[0] - Vec3::new(1.0, 92.0, 3.0)).length() < 1e-5);
        assert!((pos[1] - Vec3::new(-19.0, 92.0, 3.0)).length() < 1e-4);
        assert_eq!(b.rest_positions()[1], Vec3::new(0.0, 110.0, 0.0));
    }

    #[test]
    fn bad_files_name_the_file_and_the_problem() {
        let p = Path::new("bad.bvh");
        let check = |text: String, want: &str| {
            let err = parse_bvh(&text, p).unwrap_err().to_string();
            assert!(
                err.contains("bad.bvh") && err.contains(want),
                "{want}: {err}"
            );
        };
        // Truncated in the motion and in the hierarchy.
        let cut = TINY.rfind("1 2 3").unwrap();
        check(TINY[..cut].to_string(), "only 1 frame lines (truncated?)");
        check(TINY[..60].to_string(), "truncated?");
        check(
            TINY.replace("0.04", "0"),
            "frame time 0 s must be in [0.0001, 3600] s",
        );
        check(TINY.replace("0.04", "1e-45"), "must be in [0.0001, 3600] s");
        check(TINY.replace("0.04", "1e38"), "must be in [0.0001, 3600] s");
        // Wrong channel counts: the declaration, and a frame row.
        check(
            TINY.replace("CHANNELS 3 Xrotation", "CHANNELS 2 Xrotation"),
            "wrong channel count?",
        );
        check(
            TINY.replace("CHANNELS 3 Xrotation", "CHANNELS 4 Xrotation"),
            "declares 4 channels but channel 4 is 'End'",
        );
        check(
            TINY.replace("1 2 3 90", "1 2 3"),
            "frame 1 has 8 values, the hierarchy declares 9 channels",
        );
        check(
            TINY.replace("1 2 3 90", "1 2 3 nan"),
            "frame 1: 'nan' is not a finite number",
        );
        check(
            TINY.replace("OFFSET 0 20 0", "OFFSET 0 NaN 0"),
            "not finite",
        );
        check(TINY.replace("Frames: 2", "Frames: 1"), "more frame lines");
        let err = read_bvh(Path::new("/nonexistent/x.bvh"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/x.bvh"), "{err}");
    }
}
