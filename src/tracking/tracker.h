// Keyframe tracking: registers each frame to the reference keyframe and
// composes its place in the segment's world frame.
#pragma once

#include <cstdint>
#include <deque>
#include <functional>
#include <memory>
#include <vector>

#include <Eigen/Core>

#include "geometry/estimate.h"
#include "features/orb.h"
#include "matching/matcher.h"

namespace aeromosaic {

enum class FrameStatus {
  Ok,          // registered to a keyframe of the current segment
  Lost,        // not registered; H_ref and H_world are not valid
  NewSegment,  // first keyframe of a new segment (its world frame)
};

const char* to_string(FrameStatus status);

inline MatcherOptions registration_matcher_options() {
  MatcherOptions o;
  o.ratio = 0.8f;
  return o;
}

struct TrackerOptions {
  MatcherKind matcher_kind = MatcherKind::HashTables;
  // Registration matches with the ratio test on: real imagery (canopy,
  // water, repeated roofs) gives many ambiguous nearest neighbours, and
  // dropping them keeps RANSAC's inlier share high.
  MatcherOptions matcher = registration_matcher_options();
  Backend backend = Backend::Auto;
  RansacOptions ransac;
  // Also fit a homography and take it for a frame when it keeps the inliers
  // and fits them significantly better than ransac.model (an F test of its
  // extra parameters): nadir flight keeps the low-dof model, camera tilt
  // gets the perspective it needs.
  bool auto_homography = true;
  int min_inliers = 20;          // fewer inliers: the frame is not registered, [3, 10000]
  // ... and so is a fit whose inliers are a smaller share of the matches than
  // this: repeated texture (crop rows, roofs) can line up a few dozen false
  // matches, a real overlap gives far more, [0, 1].
  double min_inlier_ratio = 0.1;
  // A registered frame becomes the new keyframe when the fraction of the
  // reference keyframe it still covers falls below this, [0, 1].
  double keyframe_overlap = 0.6;
  // ... or when its inliers fall below this (tracking is getting thin).
  int keyframe_min_inliers = 60;
  // A frame the reference cannot register is next tried against the last
  // frame registered since the reference was made (kept for this, never a
  // keyframe until then): it is made a keyframe, at the place it was
  // registered. Stills with 60 % overlap register frame to frame but not to
  // the frame before that.
  bool fall_back_to_last_frame = true;
  int recent_keyframes = 4;      // keyframes tried after the reference fails, [1, 64]
  // Keyframes kept over all segments (oldest dropped), [1, 100000]: their
  // keypoints, descriptors and tables, never pixels (about 100 KB each).
  int max_keyframes = 256;
  // Re-localisation: a frame the current segment cannot register is looked
  // up among all kept keyframes (one hash index over their descriptors votes
  // for candidates) and registered to the best few, [0, 16] (0 = off). A
  // hit rejoins that keyframe's segment, even an earlier one.
  int relocalise_candidates = 3;
  // Drift control: a new keyframe is also matched against up to this many
  // earlier keyframes its predicted footprint overlaps, and its place is fitted
  // to all of them at once, [0, 32] (0 = chain to the reference only).
  int refine_keyframes = 4;
  int max_lost_frames = 5;       // consecutive failures before a new segment, [0, 1000]
  // Makes the matcher of each keyframe; empty: make_matcher(matcher_kind,
  // matcher, backend). Lets benchmarks put another library's matcher in.
  std::function<std::unique_ptr<Matcher>()> matcher_factory;
};

void validate(const TrackerOptions& options);

struct FrameResult {
  std::int64_t frame = -1;       // the caller's frame index
  FrameStatus status = FrameStatus::Lost;
  bool keyframe = false;         // this frame became a keyframe
  int segment = -1;              // segment id, -1 before the first segment starts
  std::int64_t ref = -1;         // frame index of the keyframe it was registered to
  int features = 0;
  int matches = 0;
  int inliers = 0;
  double overlap = 0.0;          // fraction of the reference covered by the frame
  double rms = 0.0;              // inlier RMS reprojection error, pixels
  Model model = Model::Similarity;  // the model fitted for this frame
  int anchors = 0;               // earlier keyframes a new keyframe was also fitted to
  // Registered again after lost frames, or found by re-localisation among
  // keyframes other than the reference and the recent ones.
  bool recovered = false;
  int lost_run = 0;              // consecutive lost frames before this one (when recovered)
  // Wall-clock time of this frame's stages, milliseconds.
  double match_ms = 0.0;         // descriptor matching against keyframes
  double estimate_ms = 0.0;      // RANSAC and refits
  double index_ms = 0.0;         // building a new keyframe's index (hash tables)
  Eigen::Matrix3d H_ref = Eigen::Matrix3d::Identity();    // frame px -> ref keyframe px
  Eigen::Matrix3d H_world = Eigen::Matrix3d::Identity();  // frame px -> segment's first keyframe px
};

class Tracker {
 public:
  explicit Tracker(const TrackerOptions& options = {});
  ~Tracker();
  const TrackerOptions& options() const { return options_; }

  // Registers one frame. Never throws on a featureless or unregistrable frame:
  // it reports Lost. `frame` is the caller's index, reported back as is.
  const FrameResult& process(std::int64_t frame, const Features& features);
  // Forgets all keyframes: the next frame starts a new segment (segment ids
  // keep counting up).
  void reset();
  // CPU threads of matching from now on (MatcherOptions::threads): the
  // registrations stay the same. Throws std::invalid_argument outside [0, 64].
  void set_threads(int threads);
  int segments() const { return next_segment_; }
  std::size_t keyframes_kept() const { return keyframes_.size(); }

 private:
  struct Keyframe;
  struct Attempt;  // one registration's fit, kept while another is tried
  bool register_to(const Keyframe& kf, const Features& f);
  // Matches `f` to `kf` and fits `model` frame -> keyframe into `fit`, the
  // correspondences left in src_ / dst_. With `predicted`, only matches within
  // `tolerance` px of that placement are used.
  bool fit_pair(const Keyframe& kf, const Features& f, Model model, RansacResult& fit,
                const Eigen::Matrix3d* predicted = nullptr, double tolerance = 0.0);
  bool accept(const RansacResult& fit) const;
  RansacEstimator& estimator_for(Model model);
  bool plausible_step(const Eigen::Matrix3d& H, const Features& f) const;
  Keyframe* make_keyframe(std::int64_t frame, const Features& f, const Eigen::Matrix3d& H_world);
  Keyframe* promote_last_frame();
  void keep_last_frame(const Features& f);
  void refine_keyframe(Keyframe& kf, const Features& f);
  std::unique_ptr<Matcher> new_matcher() const;
  Keyframe* relocalise(const Features& f);
  void rebuild_place_index();

  TrackerOptions options_;
  std::deque<std::unique_ptr<Keyframe>> keyframes_;  // all segments', most recent at the back
  Keyframe* ref_ = nullptr;                          // the reference keyframe, one of keyframes_
  std::vector<std::unique_ptr<Keyframe>> spare_;     // recycled keyframe storage
  RansacEstimator ransac_, ransac_h_;
  RansacResult fit_, fit_h_;
  std::vector<Match> matches_;
  std::vector<Eigen::Vector2d> src_, dst_;
  std::vector<Eigen::Vector2d> world_src_, world_dst_;  // keyframe px -> world px, for refinement
  std::vector<std::pair<double, Keyframe*>> candidates_;
  FrameResult result_;
  int segment_ = -1;       // the current segment
  int next_segment_ = 0;   // id of the next new segment
  int lost_ = 0;
  // Re-localisation index: all kept keyframes' descriptors in one matcher,
  // with the keyframe each descriptor belongs to; rebuilt when needed after
  // the keyframe set changed.
  std::unique_ptr<Matcher> place_;
  std::vector<std::uint64_t> place_words_;
  std::vector<std::int32_t> place_owner_;
  std::vector<Keyframe*> place_keyframes_;
  std::vector<int> votes_;
  std::vector<const Keyframe*> tried_;
  bool place_dirty_ = true;
  // The last frame registered since the reference keyframe was made (not a
  // keyframe), for fall_back_to_last_frame: its features (host copies) and
  // world placement.
  struct LastFrame {
    bool valid = false;
    std::int64_t frame = -1;
    int segment = -1;
    Features features;
    Eigen::Matrix3d H_world = Eigen::Matrix3d::Identity();
  } last_;
};

// Fraction of the `ref_w` x `ref_h` reference covered by a `w` x `h` frame
// mapped into it by H (convex polygon intersection), in [0, 1].
double overlap_fraction(const Eigen::Matrix3d& H, int w, int h, int ref_w, int ref_h);

}  // namespace aeromosaic
