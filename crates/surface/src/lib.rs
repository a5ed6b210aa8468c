//! The surface stage (paper §3.1, §3.4; DESIGN §2.2): a signed distance field trained by
//! NeuS volume rendering, supervised by the images and by the frozen prior's density
//! (L_σ) and colour (L_c), with the eikonal regulariser; and the mesh of its zero level set.

pub mod field;
pub mod neus;
