//! tuner (to be written)
