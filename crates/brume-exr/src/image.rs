//! The in-memory image: named `f32` channels of one size.

use std::path::PathBuf;

use crate::ExrError;

/// An image of `width * height` pixels with any number of named `f32` channels.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    /// The file the image was read from (empty when it was not read from a file); named
    /// in errors.
    pub source: PathBuf,
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// The channels, sorted by name (as EXR stores them), each `width * height` long.
    pub channels: Vec<Channel>,
}

/// One channel of an [`Image`].
#[derive(Debug, Clone, PartialEq)]
pub struct Channel {
    /// Full channel name as stored, e.g. `R` or `albedo.G` (`layer.channel`).
    pub name: String,
    /// Row-major samples, pixel (0, 0) at the top left: `data[y * width + x]`.
    pub data: Vec<f32>,
}

impl Image {
    /// The samples of the channel named exactly `name`, if any.
    pub fn channel(&self, name: &str) -> Option<&[f32]> {
        self.channels
            .iter()
            .find(|channel| channel.name == name)
            .map(|channel| channel.data.as_slice())
    }

    /// The channel names, in stored (sorted) order.
    pub fn channel_names(&self) -> Vec<&str> {
        self.channels.iter().map(|channel| channel.name.as_str()).collect()
    }

    /// Linear RGB per pixel, row-major. Uses the first of: channels `R`, `G`, `B`; the
    /// `L.R`, `L.G`, `L.B` of the one layer `L` that has all three (when exactly one
    /// does); a luminance channel `Y`, copied to all three.
    ///
    /// # Errors
    /// [`ExrError::MissingChannels`], naming [`Image::source`] and the channels found.
    pub fn rgb(&self) -> Result<Vec<[f32; 3]>, ExrError> {
        if let Some(planes) = self.rgb_planes() {
            let [red, green, blue] = planes;
            return Ok(red.iter().zip(green).zip(blue).map(|((r, g), b)| [*r, *g, *b]).collect());
        }
        if let Some(luminance) = self.channel("Y") {
            return Ok(luminance.iter().map(|y| [*y; 3]).collect());
        }
        Err(ExrError::MissingChannels {
            path: self.source.clone(),
            available: self.channels.iter().map(|channel| channel.name.clone()).collect(),
        })
    }

    /// The R, G, B planes: layer-less first, else the single layer that has all three.
    fn rgb_planes(&self) -> Option<[&[f32]; 3]> {
        let planes_of = |prefix: &str| -> Option<[&[f32]; 3]> {
            Some([
                self.channel(&format!("{prefix}R"))?,
                self.channel(&format!("{prefix}G"))?,
                self.channel(&format!("{prefix}B"))?,
            ])
        };
        if let Some(planes) = planes_of("") {
            return Some(planes);
        }
        let mut layered = self
            .channels
            .iter()
            .filter_map(|channel| channel.name.strip_suffix(".R"))
            .filter_map(|layer| planes_of(&format!("{layer}.")));
        let first = layered.next()?;
        layered.next().is_none().then_some(first)
    }
}
