//! The learned environment: its backward and the compositing's against central finite
//! differences, the basis against its defining properties.

use engine::gradcheck::{check, Tolerance};
use render::environment::{basis_len, composite, composite_backward, sh_basis, Environment};
use render::Rng;

fn directions(rng: &mut Rng, n: usize) -> Vec<f32> {
    (0..n * 3).map(|_| rng.range(-1.0, 1.0)).collect()
}

#[test]
fn uniform_environment_is_its_colour_everywhere() {
    let env = Environment::uniform(3, [0.62, 0.65, 0.7]);
    assert_eq!(env.coeffs.len(), 48);
    let c = env.eval(&directions(&mut Rng::new(1), 50));
    for px in c.chunks(3) {
        for (a, b) in px.iter().zip([0.62, 0.65, 0.7]) {
            assert!((a - b).abs() < 1e-5, "{a} vs {b}");
        }
    }
    // Saturated colours are clamped into the sigmoid's working range.
    let white = Environment::uniform(0, [1.0; 3]).eval(&[0.0, 0.0, 1.0]);
    assert!((white[0] - 0.98).abs() < 1e-5);
    assert!(Environment::from_coeffs(2, vec![0.0; 27]).is_some());
    assert!(Environment::from_coeffs(2, vec![0.0; 26]).is_none());
    assert!(Environment::from_coeffs(4, vec![0.0; 75]).is_none());
}

/// The basis is orthonormal on the sphere: a Monte-Carlo estimate of ∫ Y_i Y_j over
/// uniformly drawn directions (4π times the mean of Y_i Y_j) is δ_ij.
#[test]
fn basis_is_orthonormal_on_the_sphere() {
    let nb = basis_len(3);
    let mut rng = Rng::new(3);
    let n = 200_000;
    let mut gram = vec![0.0f64; nb * nb];
    let mut y = vec![0.0f32; nb];
    for _ in 0..n {
        // Uniform on the sphere: z uniform in [-1, 1], azimuth uniform.
        let z = rng.range(-1.0, 1.0);
        let phi = rng.range(0.0, std::f32::consts::TAU);
        let r = (1.0 - z * z).max(0.0).sqrt();
        sh_basis(3, [r * phi.cos(), r * phi.sin(), z], &mut y);
        for i in 0..nb {
            for j in 0..nb {
                gram[i * nb + j] += (y[i] * y[j]) as f64;
            }
        }
    }
    let four_pi = 4.0 * std::f64::consts::PI;
    for i in 0..nb {
        for j in 0..nb {
            let v = gram[i * nb + j] / n as f64 * four_pi;
            let want = if i == j { 1.0 } else { 0.0 };
            assert!((v - want).abs() < 0.03, "∫ Y_{i} Y_{j} = {v}, expected {want}");
        }
    }
}

#[test]
fn environment_backward_matches_finite_differences() {
    let mut rng = Rng::new(5);
    let dirs = directions(&mut rng, 12);
    for degree in 0..=3 {
        let mut env = Environment::uniform(degree, [0.3, 0.5, 0.8]);
        for c in env.coeffs.iter_mut() {
            *c += rng.range(-0.8, 0.8);
        }
        let tol = Tolerance { max_params: env.coeffs.len(), ..Default::default() };
        check(
            "environment",
            &env.coeffs,
            &[],
            |p, _| Environment::from_coeffs(degree, p.to_vec()).unwrap().eval(&dirs),
            |p, _, r| {
                let e = Environment::from_coeffs(degree, p.to_vec()).unwrap();
                let colors = e.eval(&dirs);
                let mut g = vec![0.0; p.len()];
                e.backward(&dirs, &colors, r, &mut g);
                (g, vec![])
            },
            tol,
        )
        .unwrap();
    }
}

/// Compositing on a learned background: ∂/∂opacity and ∂/∂background, with the opacity
/// and the background as the two checked variables.
#[test]
fn composite_backward_matches_finite_differences() {
    let mut rng = Rng::new(9);
    let n = 10;
    let base = [1.0, 0.5, 0.0];
    let color0: Vec<f32> = (0..n * 3).map(|_| rng.range(0.0, 1.0)).collect();
    let opacity: Vec<f32> = (0..n).map(|_| rng.range(0.0, 1.0)).collect();
    let bg: Vec<f32> = (0..n * 3).map(|_| rng.range(0.0, 1.0)).collect();
    let tol = Tolerance { max_params: n, ..Default::default() };
    check(
        "composite",
        &opacity,
        &bg,
        |o, b| {
            let mut c = color0.clone();
            composite(&mut c, o, b, base);
            c
        },
        |o, b, r| composite_backward(r, o, b, base),
        tol,
    )
    .unwrap();
}

/// `auto` learns the background of an object seen from outside, and not once the box
/// holds most cameras (what they see is then inside it), nor indoors or behind alpha.
#[test]
fn auto_learns_the_background_only_seen_from_outside() {
    let mut sc = synth::SynthConfig::object();
    (sc.views, sc.width, sc.height) = (6, 16, 12);
    let mut scene = synth::generate(&sc).to_scene();
    assert!(!scene.images_have_alpha && scene.kind == data::SceneKind::Object);
    assert!(render::BackgroundModel::Auto.learned_for(&scene));
    let mut holding = scene.clone();
    for f in &scene.frames {
        holding.bounds = holding.bounds.grow(f.pose.center());
    }
    assert!(!render::BackgroundModel::Auto.learned_for(&holding));
    assert!(render::BackgroundModel::Learned.learned_for(&holding));
    scene.images_have_alpha = true;
    assert!(!render::BackgroundModel::Auto.learned_for(&scene));
}

/// `auto` gives the prior's rays a random background in a room (every ray ends on a
/// surface in its box), not around an object nor behind alpha; `random` does everywhere.
#[test]
fn auto_draws_random_backgrounds_in_rooms_only() {
    let mut sc = synth::SynthConfig::room();
    (sc.views, sc.width, sc.height) = (6, 16, 12);
    let mut room = synth::generate(&sc).to_scene();
    assert_eq!(room.kind, data::SceneKind::Indoor);
    assert!(render::BackgroundModel::Auto.random_for(&room));
    assert!(!render::BackgroundModel::Fixed.random_for(&room));
    let mut sc = synth::SynthConfig::object();
    (sc.views, sc.width, sc.height) = (6, 16, 12);
    let object = synth::generate(&sc).to_scene();
    assert!(!render::BackgroundModel::Auto.random_for(&object));
    assert!(render::BackgroundModel::Random.random_for(&object));
    room.images_have_alpha = true;
    assert!(!render::BackgroundModel::Auto.random_for(&room));
}
